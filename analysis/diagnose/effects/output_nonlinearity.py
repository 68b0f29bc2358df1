"""Diagnosis hooks of ``static_output_nonlinearity``
(:class:`jitterloop.plant.effects.StaticOutputNonlinearity`).

A quadratic output characteristic about the segment's mean output, its
curvature fitted by a grid and bounded Brent.
"""

from __future__ import annotations

import numpy as np

from jitterloop.plant.effects import StaticOutputNonlinearity

from jitterloop.analysis.diagnose.effects.base import DiagnosisEffect, Fitted, register, scalar_fit

__all__ = ["OutputNonlinearityHooks"]


class OutputNonlinearityHooks(DiagnosisEffect):
    """``y + c2 (y - y_ref)^2`` measured."""

    name = "static_output_nonlinearity"
    what = "a curved (quadratic) static output characteristic"

    def fit(self, seg):
        y_ref = float(np.mean(seg.y))
        span = float(np.ptp(seg.y)) or 1.0
        c2 = scalar_fit(seg, lambda v: (StaticOutputNonlinearity(v, y_ref),), np.linspace(-2, 2, 21) / span)
        return Fitted(self.name, {"c2": c2, "y_ref": y_ref}, (StaticOutputNonlinearity(c2, y_ref),), 1)


register(OutputNonlinearityHooks())
