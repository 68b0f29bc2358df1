"""Backlash (play) between the command and the applied input.

What it models: the play operator of total width ``width`` (MATLAB's
Backlash block "deadband width"): the applied value ``b`` stays put while the
command moves inside ``[b - width/2, b + width/2]`` and is dragged along when
the command leaves it. Applied to the held (piecewise-constant) input, the
operator is exact at every input change. The initial contact is centred
(``b = u[0]``). What it omits: impact dynamics at the contact, friction in
the gap, asymmetric play.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from jitterloop.plant.effects.base import Effect, check_range

__all__ = ["Backlash"]


@dataclass(frozen=True)
class Backlash(Effect):
    """Play operator of total width ``width``.

    Parameters
    ----------
    width : float
        Total play, ``width >= 0``.

    Examples
    --------
    >>> Backlash(1.0).map_input([0.0, 0.4, 1.0, 0.8, -1.0]).tolist()
    [0.0, 0.0, 0.5, 0.5, -0.5]
    """

    width: float
    name: ClassVar[str] = "backlash"
    stage: ClassVar[str] = "input"
    main: ClassVar[str] = "width"
    param_names: ClassVar[tuple[str, ...]] = ("width",)

    def __post_init__(self) -> None:
        object.__setattr__(self, "width", check_range(self.name, "width", self.width, lo=0.0))

    def map_input(self, u, b0: float | None = None) -> np.ndarray:
        """The applied values for the sequence of commands ``u`` (in event order).

        ``b0`` is the applied value before the first command (default ``u[0]``:
        the play is centred).
        """
        u = np.asarray(u, float)
        out = np.empty_like(u)
        if u.size == 0:
            return out
        half = 0.5 * self.width
        b = float(u[0]) if b0 is None else float(b0)
        for i, v in enumerate(u.tolist()):
            if v > b + half:
                b = v - half
            elif v < b - half:
                b = v + half
            out[i] = b
        return out
