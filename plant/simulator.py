"""Exact event-driven simulation of a continuous plant.

The input is piecewise constant and may change at any instant (the
actuation moments ``kh + tau_k``); between two events the state is
propagated in closed form with the matrix exponential
(:func:`jitterloop.plant.discretize.zoh_step`), so there is no integration grid and no
step-size error. Measurement noise, when asked for, comes from a seeded
generator and never touches the state.

What this model omits: process noise and disturbances (add them as effects),
and anything that changes between events other than the linear flow.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from jitterloop.plant.discretize import propagate
from jitterloop.plant.lti import LtiPlant

__all__ = ["PlantState", "PlantSimulator"]


@dataclass(frozen=True)
class PlantState:
    """The whole state of a simulated plant: time, state vector, held input."""

    t: float
    x: np.ndarray
    u: float

    def __eq__(self, other) -> bool:  # arrays compare element-wise
        return (
            isinstance(other, PlantState)
            and self.t == other.t
            and self.u == other.u
            and np.array_equal(self.x, other.x)
        )


@dataclass
class PlantSimulator:
    """Event-driven simulator of an :class:`~jitterloop.plant.lti.LtiPlant`.

    Parameters
    ----------
    plant : LtiPlant
    x0 : array_like, optional
        Initial state (default: at rest).
    t0 : float
        Initial time.
    noise_std : float
        Standard deviation of white Gaussian measurement noise added by
        :meth:`measure` (0 for none).
    seed : int, optional
        Seed of the noise generator.

    Examples
    --------
    >>> from jitterloop.plant.lti import plant_from_tf
    >>> sim = PlantSimulator(plant_from_tf([1.0], [1.0, 1.0]))
    >>> sim.apply(0.0, 1.0)
    >>> round(sim.measure(1.0), 6)   # 1 - e^-1
    0.632121
    """

    plant: LtiPlant
    x0: np.ndarray | None = None
    t0: float = 0.0
    noise_std: float = 0.0
    seed: int | None = None
    state: PlantState = field(init=False)
    segments: list = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = self.plant.order
        x = np.zeros(n) if self.x0 is None else np.asarray(self.x0, dtype=float).reshape(n).copy()
        self.state = PlantState(float(self.t0), x, 0.0)
        self._rng = np.random.default_rng(self.seed)
        self._C = self.plant.C[0]
        self.segments = []  # (t_start, u) at every input change

    def advance_to(self, t: float) -> None:
        """Propagate the state exactly to time ``t`` under the held input."""
        s = self.state
        dt = t - s.t
        if dt < 0:
            raise ValueError(f"time runs forward only: at t = {s.t!r}, asked for t = {t!r}")
        if dt == 0:
            return
        self.state = PlantState(t, propagate(self.plant, s.x, s.u, dt), s.u)

    def apply(self, t: float, u: float) -> None:
        """Advance to ``t`` and hold the new input ``u`` from then on."""
        if not np.isfinite(u):
            raise ValueError(f"expected a finite input, got u = {u!r} at t = {t!r}")
        self.advance_to(t)
        self.state = PlantState(self.state.t, self.state.x, float(u))
        self.segments.append((float(t), float(u)))

    def output(self, t: float) -> float:
        """Noise-free output ``C x(t)``."""
        self.advance_to(t)
        return float(self._C @ self.state.x) if self.plant.order > 1 else float(self.state.x[0])

    def measure(self, t: float) -> float:
        """Output at ``t`` plus measurement noise, as a sensor reads it."""
        y = self.output(t)
        if self.noise_std > 0:
            y += float(self._rng.normal(0.0, self.noise_std))
        return y
