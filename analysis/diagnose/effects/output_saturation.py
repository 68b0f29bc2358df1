"""Diagnosis hooks of ``output_saturation`` (:class:`jitterloop.plant.effects.OutputSaturation`).

Read off the data: a limit is where at least 1 % of the samples (3 at
least) sit at the record's extreme value.
"""

from __future__ import annotations

import numpy as np

from jitterloop.plant.effects import OutputSaturation

from jitterloop.analysis.diagnose.effects.base import DiagnosisEffect, Fitted, register

__all__ = ["OutputSaturationHooks"]


class OutputSaturationHooks(DiagnosisEffect):
    """A hard limit on the measured output."""

    name = "output_saturation"
    what = "a hard limit on the measured output"

    def fit(self, seg):
        y = seg.y
        span = float(np.ptp(y)) or 1.0
        tol = 1e-9 * span + 1e-12
        at_max = np.sum(y >= y.max() - tol)
        at_min = np.sum(y <= y.min() + tol)
        need = max(3, int(0.01 * y.size))
        hi = float(y.max()) if at_max >= need else float("inf")
        lo = float(y.min()) if at_min >= need else float("-inf")
        if not (np.isfinite(hi) or np.isfinite(lo)):
            return None
        return Fitted(self.name, {"y_min": lo, "y_max": hi}, (OutputSaturation(lo, hi),),
                      int(np.isfinite(hi)) + int(np.isfinite(lo)))


register(OutputSaturationHooks())
