"""Diagnosis hooks of ``sensor_offset`` (:class:`jitterloop.plant.effects.SensorOffset`).

The output is linear in the offset and the initial state: closed-form
least squares.
"""

from __future__ import annotations

import numpy as np

from jitterloop.plant.effects import SensorOffset, sampled_response

from jitterloop.analysis.diagnose.effects.base import DiagnosisEffect, Fitted, register

__all__ = ["SensorOffsetHooks"]


class SensorOffsetHooks(DiagnosisEffect):
    """A constant bias on the measurement."""

    name = "sensor_offset"
    what = "a constant sensor offset"

    def fit(self, seg):
        base = seg.base_effects()
        r = sampled_response(seg.plant, seg.h, seg.u, base, u_init=float(seg.u[0]), O=seg.free(seg.plant))
        M = np.column_stack([np.ones(seg.n), r.O])
        coef, *_ = np.linalg.lstsq(M, seg.y - r.y_forced, rcond=None)
        c = float(coef[0])
        return Fitted(self.name, {"offset": c}, (SensorOffset(c),), 1)

    def case_parameters(self, m, h, su, sy, sign):
        return {"offset": sign * 0.6 * sy * m}


register(SensorOffsetHooks())
