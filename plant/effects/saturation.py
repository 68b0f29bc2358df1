"""Actuator saturation: the applied input is clipped to ``[u_min, u_max]``.

What it models: a hard, memory-free limit of the actuator (the command is
computed freely, the plant receives ``clip(u, u_min, u_max)``). What it
omits: rate limits, soft (smooth) saturation and anti-windup in the
controller.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from jitterloop.plant.effects.base import Effect, EffectError, check_finite

__all__ = ["Saturation"]


@dataclass(frozen=True)
class Saturation(Effect):
    """Clip the applied input to ``[u_min, u_max]``.

    Parameters
    ----------
    u_min, u_max : float
        Limits, ``u_min < u_max``.

    Examples
    --------
    >>> Saturation(-1.0, 2.0).map_input([-3.0, 0.5, 5.0]).tolist()
    [-1.0, 0.5, 2.0]
    """

    u_min: float
    u_max: float
    name: ClassVar[str] = "saturation"
    stage: ClassVar[str] = "input"
    main: ClassVar[str] = "u_max"
    param_names: ClassVar[tuple[str, ...]] = ("u_min", "u_max")

    def __post_init__(self) -> None:
        lo = check_finite(self.name, "u_min", self.u_min)
        hi = check_finite(self.name, "u_max", self.u_max)
        if not lo < hi:
            raise EffectError(f"saturation: expected u_min < u_max, got u_min = {lo!r}, u_max = {hi!r}")
        object.__setattr__(self, "u_min", lo)
        object.__setattr__(self, "u_max", hi)

    def map_input(self, u) -> np.ndarray:
        """The applied values for commanded values ``u``."""
        return np.clip(np.asarray(u, float), self.u_min, self.u_max)
