"""Output quantisation: the measurement is rounded to multiples of ``step``.

What it models: a uniform mid-tread quantiser (an ADC or a fixed-point
sensor reading), ``step * round(y / step)``, applied after measurement
noise. What it omits: a finite range (see
:mod:`jitterloop.plant.effects.output_saturation`), non-uniform codes, dither.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from jitterloop.plant.effects.base import Effect, check_range

__all__ = ["Quantization"]


@dataclass(frozen=True)
class Quantization(Effect):
    """Round the measured output to multiples of ``step``.

    Parameters
    ----------
    step : float
        Quantisation step, ``step > 0``.

    Examples
    --------
    >>> Quantization(0.5).map_output([0.2, 0.3, -0.8]).tolist()
    [0.0, 0.5, -1.0]
    """

    step: float
    name: ClassVar[str] = "quantization"
    stage: ClassVar[str] = "output"
    main: ClassVar[str] = "step"
    param_names: ClassVar[tuple[str, ...]] = ("step",)

    def __post_init__(self) -> None:
        object.__setattr__(self, "step", check_range(self.name, "step", self.step, lo=0.0, lo_open=True))

    def map_output(self, y) -> np.ndarray:
        """The measured values for outputs ``y``."""
        return self.step * np.round(np.asarray(y, float) / self.step)
