"""Actuator lag: an unmodelled first-order ``1 / (T s + 1)`` at the input.

What it models: actuator dynamics in series with the plant (a motor's
electrical time constant, a valve's response). The simulation is exact: the
plant is augmented to ``num(s) / (den(s) (T s + 1))``, one more state, and
runs on the same matrix exponentials. What it omits: rate limits and
nonlinear actuator dynamics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from jitterloop.plant.lti import LtiPlant
from jitterloop.plant.effects.base import Effect, check_range

__all__ = ["ActuatorLag"]


@dataclass(frozen=True)
class ActuatorLag(Effect):
    """First-order lag of time constant ``time_constant`` in series.

    Parameters
    ----------
    time_constant : float
        ``T > 0`` seconds.

    Examples
    --------
    >>> from jitterloop.plant.lti import plant_from_tf
    >>> ActuatorLag(2.0).augment(plant_from_tf([1.0], [1.0, 1.0])).den
    (1.0, 1.5, 0.5)
    """

    time_constant: float
    name: ClassVar[str] = "actuator_lag"
    stage: ClassVar[str] = "plant"
    main: ClassVar[str] = "time_constant"
    param_names: ClassVar[tuple[str, ...]] = ("time_constant",)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "time_constant", check_range(self.name, "time_constant", self.time_constant, lo=0.0, lo_open=True)
        )

    def augment(self, plant: LtiPlant) -> LtiPlant:
        """The plant with the lag in series (order + 1, same static gain)."""
        return LtiPlant(plant.num, tuple(np.polymul(plant.den, [self.time_constant, 1.0])))
