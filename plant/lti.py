"""Continuous-time SISO plants: what the loop controls.

A plant is held as a state-space realisation (A, B, C) of a strictly proper
transfer function, so that the exact discretisation (:mod:`jitterloop.plant.discretize`)
and the event-driven simulator (:mod:`jitterloop.plant.simulator`) share one matrix set.
The paper's two plants, eq. (1) and (2), are presets with the sampling periods
of section 4.

What this model omits: direct feedthrough (the transfer function must be
strictly proper), multi-input plants, and anything non-linear (see the effect
modules of :mod:`plant`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["LtiPlant", "PlantPreset", "PRESETS", "plant_from_tf", "preset"]


class PlantError(ValueError):
    """A transfer function that cannot be a plant of this project."""


def _as_poly(coefficients, what: str) -> np.ndarray:
    poly = np.atleast_1d(np.asarray(coefficients, dtype=float)).ravel()
    if poly.size == 0 or not np.all(np.isfinite(poly)):
        raise PlantError(f"{what}: expected finite polynomial coefficients, got {coefficients!r}")
    nonzero = np.flatnonzero(poly)
    if nonzero.size == 0:
        raise PlantError(f"{what}: expected a non-zero polynomial, got {coefficients!r}")
    return poly[nonzero[0]:]


@dataclass(frozen=True)
class LtiPlant:
    """A strictly proper continuous SISO plant ``Y(s)/U(s) = num(s)/den(s)``.

    Parameters
    ----------
    num, den : sequence of float
        s-domain coefficients, highest power first (``den`` need not be monic).

    Attributes
    ----------
    A, B, C : ndarray
        Observable-canonical realisation, ``dx/dt = A x + B u``, ``y = C x``.
        Observable form keeps ``y = x[0]``, which is eq. (7) for a first-order
        plant.

    Examples
    --------
    >>> p = plant_from_tf([0.05], [1, 0.05])
    >>> p.order, float(p.A[0, 0]), float(p.dc_gain)
    (1, -0.05, 1.0)
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    A: np.ndarray = field(init=False, repr=False, compare=False)
    B: np.ndarray = field(init=False, repr=False, compare=False)
    C: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        num = _as_poly(self.num, "numerator")
        den = _as_poly(self.den, "denominator")
        if den.size < 2:
            raise PlantError(f"denominator: expected degree >= 1, got {self.den!r}")
        if num.size >= den.size:
            raise PlantError(
                f"expected a strictly proper transfer function (deg num < deg den), "
                f"got deg num = {num.size - 1}, deg den = {den.size - 1}"
            )
        num, den = num / den[0], den / den[0]
        n = den.size - 1
        padded = np.concatenate([np.zeros(n - num.size), num])
        # Observable canonical form: x1' = -a1 x1 + x2 + b1 u, ..., y = x1.
        A = np.zeros((n, n))
        A[:, 0] = -den[1:]
        A[:-1, 1:] = np.eye(n - 1)
        object.__setattr__(self, "num", tuple(float(v) for v in num))
        object.__setattr__(self, "den", tuple(float(v) for v in den))
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", padded.reshape(n, 1))
        C = np.zeros((1, n))
        C[0, 0] = 1.0
        object.__setattr__(self, "C", C)
        for m in (self.A, self.B, self.C):
            m.setflags(write=False)

    @property
    def order(self) -> int:
        """State dimension n."""
        return self.A.shape[0]

    @property
    def dc_gain(self) -> float:
        """Static gain ``num(0)/den(0)`` (inf for an integrating plant)."""
        if self.den[-1] == 0.0:
            return float("inf")
        return self.num[-1] / self.den[-1]

    def to_control(self):
        """The plant as a :class:`control.TransferFunction`."""
        import control

        return control.tf(list(self.num), list(self.den))


def plant_from_tf(num, den=None) -> LtiPlant:
    """Build a plant from coefficients or from a python-control system.

    Parameters
    ----------
    num : sequence of float or control.TransferFunction or control.StateSpace
        Numerator coefficients (highest power first), or a SISO python-control
        object, in which case ``den`` must be omitted.
    den : sequence of float, optional
        Denominator coefficients.

    Examples
    --------
    >>> import control
    >>> plant_from_tf(control.tf([1.5], [1, 0.5, 1.5])).den
    (1.0, 0.5, 1.5)
    """
    if den is None:
        try:
            import control
        except ImportError as exc:  # pragma: no cover - control is a dependency
            raise PlantError("a python-control object needs the 'control' package") from exc
        if isinstance(num, control.StateSpace):
            num = control.ss2tf(num)
        if not isinstance(num, control.TransferFunction):
            raise PlantError(f"expected num and den, or a python-control system, got {num!r}")
        if num.ninputs != 1 or num.noutputs != 1:
            raise PlantError(f"expected a SISO system, got {num.noutputs}x{num.ninputs}")
        if num.dt not in (0, None):
            raise PlantError(f"expected a continuous-time system, got dt = {num.dt}")
        return LtiPlant(tuple(num.num[0][0]), tuple(num.den[0][0]))
    return LtiPlant(tuple(np.atleast_1d(num)), tuple(np.atleast_1d(den)))


@dataclass(frozen=True)
class PlantPreset:
    """A plant of the paper with its sampling period and experiment windows.

    Attributes
    ----------
    name : str
        Registry name.
    plant : LtiPlant
        Eq. (1) or (2).
    h : float
        Sampling period (s), section 4: the upper limit of the rule of thumb.
    ref_delay : float
        The constant MAC + computing delay of the reference test (s).
    ise_window : tuple of float
        ``(t_start, t_end)`` of the paper's ISE (section 5).
    """

    name: str
    plant: LtiPlant
    h: float
    ref_delay: float
    ise_window: tuple[float, float]


PRESETS: dict[str, PlantPreset] = {
    "first": PlantPreset("first", LtiPlant((0.05,), (1.0, 0.05)), 2.8, 8.2e-3, (70.0, 224.0)),
    "second": PlantPreset("second", LtiPlant((1.5,), (1.0, 0.5, 1.5)), 0.33, 0.76e-3, (9.9, 26.4)),
}


def preset(name: str) -> PlantPreset:
    """Look a paper plant up by name; an unknown name lists the valid ones."""
    try:
        return PRESETS[name]
    except KeyError:
        raise PlantError(f"unknown plant {name!r}; valid plants: {', '.join(PRESETS)}") from None
