"""Actuator dead zone: small commands do nothing.

What it models: ``applied = 0`` if ``|u| < width``, else ``u - sign(u) width``
(the issue's convention: ``width`` is the half-width of the dead band, a
continuous map). What it omits: asymmetric bands, hysteresis (see
:mod:`jitterloop.plant.effects.backlash`) and a dead band centred away from zero.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from jitterloop.plant.effects.base import Effect, check_range

__all__ = ["DeadZone"]


@dataclass(frozen=True)
class DeadZone(Effect):
    """Continuous dead zone of half-width ``width`` around zero.

    Parameters
    ----------
    width : float
        ``width >= 0``.

    Examples
    --------
    >>> DeadZone(0.5).map_input([-2.0, 0.3, 1.0]).tolist()
    [-1.5, 0.0, 0.5]
    """

    width: float
    name: ClassVar[str] = "dead_zone"
    stage: ClassVar[str] = "input"
    main: ClassVar[str] = "width"
    param_names: ClassVar[tuple[str, ...]] = ("width",)

    def __post_init__(self) -> None:
        object.__setattr__(self, "width", check_range(self.name, "width", self.width, lo=0.0))

    def map_input(self, u) -> np.ndarray:
        """The applied values for commanded values ``u``."""
        u = np.asarray(u, float)
        return np.sign(u) * np.maximum(np.abs(u) - self.width, 0.0)
