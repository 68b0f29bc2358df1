"""Dead time: every command is applied ``delay`` seconds after it was computed.

What it models: a constant transport or computing delay, fractional or
longer than the sampling period (eq. 8-11 with ``d`` whole samples plus a
fraction). What it omits: delay variation (see
:mod:`jitterloop.plant.effects.variable_delay`) and reordering.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from jitterloop.plant.effects.base import Effect, check_range

__all__ = ["DeadTime"]


@dataclass(frozen=True)
class DeadTime(Effect):
    """Constant input delay ``delay >= 0`` seconds.

    Examples
    --------
    >>> t, u = DeadTime(0.5).schedule([0.0, 1.0], [1.0, 2.0], h=1.0, rng=None)
    >>> t.tolist(), u.tolist()
    ([0.5, 1.5], [1.0, 2.0])
    """

    delay: float
    name: ClassVar[str] = "dead_time"
    stage: ClassVar[str] = "schedule"
    main: ClassVar[str] = "delay"
    param_names: ClassVar[tuple[str, ...]] = ("delay",)

    def __post_init__(self) -> None:
        object.__setattr__(self, "delay", check_range(self.name, "delay", self.delay, lo=0.0))

    def schedule(self, t, u, h: float, rng, k0: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Shift every actuation event by ``delay``."""
        return np.asarray(t, float) + self.delay, np.asarray(u, float)
