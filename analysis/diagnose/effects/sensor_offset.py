"""Diagnosis hooks of ``sensor_offset`` (:class:`jitterloop.plant.effects.SensorOffset`).

The output is linear in the offset and the initial state: closed-form
least squares.
"""

from __future__ import annotations

import numpy as np

from jitterloop.plant.effects import SensorOffset

from jitterloop.analysis.diagnose.effects.base import Ranges, DiagnosisEffect, Fitted, forced_and_free, register

__all__ = ["SensorOffsetHooks"]


class SensorOffsetHooks(DiagnosisEffect):
    """A constant bias on the measurement."""

    name = "sensor_offset"
    what = "a constant sensor offset"

    def fit(self, seg):
        y_forced, O = forced_and_free(seg)
        M = np.column_stack([np.ones(seg.n), O])
        coef, *_ = np.linalg.lstsq(M, seg.y - y_forced, rcond=None)
        c = float(coef[0])
        return Fitted(self.name, {"offset": c}, (SensorOffset(c),), 1)

    def case_parameters(self, m, h, su, sy, sign):
        return {"offset": sign * 0.6 * sy * m}

    def implausible(self, params, ranges: Ranges):
        c = params["offset"]
        return "" if abs(c) <= ranges.y_span else f"offset {c:.4g} larger than the output's span {ranges.y_span:.4g}"


register(SensorOffsetHooks())
