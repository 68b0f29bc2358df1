"""Input offset: a constant force or torque at the plant input.

What it models: the plant is driven by ``u + offset`` (a bias of the
actuator's amplifier, gravity on an axis, a preload spring). What it
omits: offsets that drift or depend on the direction of motion (see
:mod:`jitterloop.plant.effects.asymmetric_friction`), and any offset on
the measurement (:mod:`jitterloop.plant.effects.sensor_offset`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from jitterloop.plant.effects.base import Effect, check_finite

__all__ = ["InputOffset"]


@dataclass(frozen=True)
class InputOffset(Effect):
    """Add a constant ``offset`` to the applied input.

    Examples
    --------
    >>> InputOffset(0.25).map_input([1.0, -1.0]).tolist()
    [1.25, -0.75]
    """

    offset: float
    name: ClassVar[str] = "input_offset"
    stage: ClassVar[str] = "input"
    main: ClassVar[str] = "offset"
    param_names: ClassVar[tuple[str, ...]] = ("offset",)

    def __post_init__(self) -> None:
        object.__setattr__(self, "offset", check_finite(self.name, "offset", self.offset))

    def map_input(self, u) -> np.ndarray:
        """The applied values for commanded values ``u``."""
        return np.asarray(u, float) + self.offset
