"""Gain mismatch: the true static gain is ``gain_ratio`` times the nominal.

What it models: a constant factor on the applied input (for a linear plant
the same as scaling the whole transfer function). What it omits: gains that
depend on the operating point or drift in time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from jitterloop.plant.effects.base import Effect, EffectError, check_finite

__all__ = ["GainMismatch"]


@dataclass(frozen=True)
class GainMismatch(Effect):
    """Scale the applied input by ``gain_ratio`` (true gain / nominal gain).

    Parameters
    ----------
    gain_ratio : float
        Non-zero.

    Examples
    --------
    >>> GainMismatch(1.5).map_input([2.0]).tolist()
    [3.0]
    """

    gain_ratio: float
    name: ClassVar[str] = "gain_mismatch"
    stage: ClassVar[str] = "input"
    main: ClassVar[str] = "gain_ratio"
    param_names: ClassVar[tuple[str, ...]] = ("gain_ratio",)

    def __post_init__(self) -> None:
        g = check_finite(self.name, "gain_ratio", self.gain_ratio)
        if g == 0.0:
            raise EffectError("gain_mismatch: expected a non-zero gain_ratio, got 0")
        object.__setattr__(self, "gain_ratio", g)

    def map_input(self, u) -> np.ndarray:
        """The applied values for commanded values ``u``."""
        return self.gain_ratio * np.asarray(u, float)
