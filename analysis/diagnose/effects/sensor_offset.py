"""Diagnosis hooks of ``sensor_offset`` (:class:`jitterloop.plant.effects.SensorOffset`).

The output is linear in the offset and the initial state: closed-form
least squares. A constant is also what slowly wandering (coloured) noise
looks like over a short record, so the offset must stand out from the
uncertainty of a mean under that noise (:func:`offset_t`, both folds'
estimates combined, :data:`OFFSET_Z`).
"""

from __future__ import annotations

import numpy as np

from jitterloop.plant.effects import SensorOffset

from jitterloop.analysis.diagnose.effects.base import Ranges, DiagnosisEffect, Fitted, forced_and_free, register
from jitterloop.analysis.diagnose.residual import effective_samples
from jitterloop.analysis.diagnose.simulation import predict_state

__all__ = ["SensorOffsetHooks", "offset_t", "OFFSET_Z"]

#: Combined |t| an offset needs over the two folds (two-sided 0.1 %). Strict: the generator's clean case
#: with AR(1) noise (pole 0.9) on the slow first-order plant reaches |t| = 2.4 from the noise's wander alone,
#: the concealed offsets 14-26 (docs/diagnosis.md).
OFFSET_Z = 3.29


def offset_t(offset: float, residual) -> float:
    """``offset / se`` with ``se = std(residual) / sqrt(n_eff)`` (Bartlett's effective samples).

    Why: the standard error of a mean under coloured noise is the white one
    with ``n`` replaced by the effective sample count; ``residual`` is the
    fit's residual with the offset removed.

    Examples
    --------
    >>> round(offset_t(0.1, np.array([1.0, -1.0] * 50)), 3)
    1.0
    """
    r = np.asarray(residual, float)
    sd = float(np.std(r))
    return float(offset / (sd / np.sqrt(effective_samples(r)))) if sd > 0 else float("inf")


class SensorOffsetHooks(DiagnosisEffect):
    """A constant bias on the measurement."""

    name = "sensor_offset"
    what = "a constant sensor offset"

    def fit(self, seg):
        y_forced, O = forced_and_free(seg)
        M = np.column_stack([np.ones(seg.n), O])
        coef, *_ = np.linalg.lstsq(M, seg.y - y_forced, rcond=None)
        c = float(coef[0])
        t = offset_t(c, seg.y - y_forced - M @ coef)
        return Fitted(self.name, {"offset": c}, (SensorOffset(c),), 1, {"t": t})

    def predict(self, fitted, seg):
        return predict_state(seg, fitted.effects, refine=True)[0], {"offset_t": fitted.extra.get("t", np.inf)}

    def held_out_check(self, facts):
        # the folds are independent: their t values add to a standard normal over sqrt(folds)
        ts = [f["offset_t"] for f in facts if "offset_t" in f]
        z = float(np.sum(ts) / np.sqrt(len(ts))) if ts else np.inf
        if abs(z) < OFFSET_Z:
            return (f"the offset does not stand out from the noise's slow wander (combined t = {z:.2f}, "
                    f"|t| < {OFFSET_Z} with n_eff effective samples)")
        return ""

    def case_parameters(self, m, h, su, sy, sign):
        return {"offset": sign * 0.6 * sy * m}

    def implausible(self, params, ranges: Ranges):
        c = params["offset"]
        return "" if abs(c) <= ranges.y_span else f"offset {c:.4g} larger than the output's span {ranges.y_span:.4g}"


register(SensorOffsetHooks())
