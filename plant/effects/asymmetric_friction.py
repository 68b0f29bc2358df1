"""Asymmetric Coulomb friction with a viscous-friction mismatch, integrated exactly.

What it models: a force at the plant input of ``-fc_pos`` while the
velocity is positive, ``+fc_neg`` while it is negative (direction-dependent
friction, as a ball screw or a geared drive shows), stick-slip at zero
velocity (the body sticks while the rest of the input force stays within
``[-fc_neg, fc_pos]``), and a viscous force ``-viscous v`` the nominal
model's damping leaves out (negative: the nominal model has too much). The
velocity ``v`` is the output for a first-order velocity plant, ``dy/dt``
for relative degree two or more (as :class:`~.coulomb_friction.CoulombFriction`).
What it omits: stiction above the sliding level (Stribeck), position
dependence, and velocity reversals shorter than a sub-step.

Method: the viscous term is linear, so it changes the plant,
``num / (den + viscous num)`` (velocity = output) or
``num / (den + viscous s num)`` (velocity = ``dy/dt``), in the same
observable-canonical state (:meth:`AsymmetricFriction.augment`, applied by
:func:`~.simulate.augmented_plant`); the Coulomb part then runs the exact
event-driven hybrid integration of :class:`~.coulomb_friction.CoulombFriction`
with the two levels (linear flow per mode, guards refined by Brent's method).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from jitterloop.plant.lti import LtiPlant
from jitterloop.plant.effects.base import Effect, EffectError, check_finite, check_range
from jitterloop.plant.effects.coulomb_friction import CoulombFriction

__all__ = ["AsymmetricFriction"]


@dataclass(frozen=True)
class AsymmetricFriction(Effect):
    """Coulomb friction ``fc_pos`` / ``fc_neg`` (input units) and a viscous mismatch ``viscous``.

    Parameters
    ----------
    fc_pos, fc_neg : float
        Friction magnitudes against positive and negative velocity, ``>= 0``.
    viscous : float
        Extra viscous coefficient (input units per unit velocity); the
        plant with it must keep ``c_v B > 0``.
    velocity : {"auto", "output", "derivative"}
    substeps : int
        As :class:`~.coulomb_friction.CoulombFriction`.

    Examples
    --------
    >>> from jitterloop.plant.lti import plant_from_tf
    >>> p = AsymmetricFriction(0.2, 0.5, viscous=1.0).augment(plant_from_tf([2.0], [1.0, 1.0]))
    >>> p.den                 # s + 1 + 1.0 * 2
    (1.0, 3.0)
    """

    fc_pos: float
    fc_neg: float
    viscous: float = 0.0
    velocity: str = "auto"
    substeps: int = 8
    name: ClassVar[str] = "asymmetric_friction"
    stage: ClassVar[str] = "force"
    main: ClassVar[str] = "fc_pos"
    param_names: ClassVar[tuple[str, ...]] = ("fc_pos", "fc_neg", "viscous")

    def __post_init__(self) -> None:
        object.__setattr__(self, "fc_pos", check_range(self.name, "fc_pos", self.fc_pos, lo=0.0))
        object.__setattr__(self, "fc_neg", check_range(self.name, "fc_neg", self.fc_neg, lo=0.0))
        object.__setattr__(self, "viscous", check_finite(self.name, "viscous", self.viscous))
        if self.velocity not in ("auto", "output", "derivative"):
            raise EffectError(
                f"asymmetric_friction: expected velocity 'auto', 'output' or 'derivative', got {self.velocity!r}"
            )
        if int(self.substeps) < 1:
            raise EffectError(f"asymmetric_friction: expected substeps >= 1, got {self.substeps!r}")

    @property
    def levels(self) -> tuple[float, float]:
        """``(fc_pos, fc_neg)``."""
        return (self.fc_pos, self.fc_neg)

    def _kind(self, plant: LtiPlant) -> str:
        return ("output" if plant.order == 1 else "derivative") if self.velocity == "auto" else self.velocity

    def augment(self, plant: LtiPlant) -> LtiPlant:
        """The plant with the viscous force ``-viscous v`` closed around it (same state)."""
        if self.viscous == 0.0:
            return plant
        num = np.asarray(plant.num, float)
        den = np.asarray(plant.den, float)
        fb = num if self._kind(plant) == "output" else np.polymul(num, [1.0, 0.0])
        if fb.size >= den.size:
            raise EffectError("asymmetric_friction: velocity = dy/dt needs a plant of relative degree >= 2")
        den = den + np.concatenate([np.zeros(den.size - fb.size), self.viscous * fb])
        if not den[0] != 0:
            raise EffectError(f"asymmetric_friction: viscous = {self.viscous!r} cancels the plant's leading term")
        return LtiPlant(tuple(num), tuple(den))

    # the hybrid flow and the velocity row are Coulomb friction's, with this effect's two levels
    velocity_row = CoulombFriction.velocity_row
    velocity_of = CoulombFriction.velocity_of
    _decide = CoulombFriction._decide
    flow = CoulombFriction.flow
    kernel = CoulombFriction.kernel
