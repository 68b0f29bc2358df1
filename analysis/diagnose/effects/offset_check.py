"""Whether a fitted constant stands out from the noise's slow wander (offset effects).

A constant offset is also what slowly wandering (coloured) noise looks like
over a short record: the generator's clean case with AR(1) noise (pole 0.9)
on the slow first-order plant took a sensor offset, then an input offset, at
score 0.7 under the blocked cross-validation, both folds "improved". The
offset's t value (its least-squares standard error, widened for coloured
noise by Bartlett's effective samples) is computed on each fold it was
fitted on, the two combined, and the candidate ruled out below
:data:`OFFSET_Z`.
"""

from __future__ import annotations

import numpy as np

from jitterloop.analysis.diagnose.residual import effective_samples
from jitterloop.analysis.diagnose.simulation import predict_state

__all__ = ["OFFSET_Z", "coefficient_t", "OffsetCheck"]

#: Combined |t| an offset needs over the two folds (two-sided 0.1 %). Strict: the clean AR(1) case reaches
#: |t| = 2.4 from the noise's wander alone, the generator's concealed offsets 14-26 (docs/diagnosis.md).
OFFSET_Z = 3.29


def coefficient_t(M, residual, value: float, j: int = 0) -> float:
    """t value ``value / se_j`` of coefficient ``j`` of the least-squares fit ``y ~ M c``.

    Why: ``se_j = s sqrt((M'M)^-1_jj)`` (``s`` from ``residual``) is the
    white-noise standard error; under coloured noise ``n`` samples carry the
    information of ``n_eff`` (Bartlett), so ``se_j`` is widened by
    ``sqrt(n / n_eff)``.

    Examples
    --------
    A mean of 0.1 under unit alternating noise of 100 samples (white: n_eff = n):

    >>> round(coefficient_t(np.ones((100, 1)), np.array([1.0, -1.0] * 50), 0.1), 3)
    0.995
    """
    M = np.asarray(M, float)
    r = np.asarray(residual, float)
    n = r.size
    s2 = float(r @ r) / max(n - M.shape[1], 1)
    var = float(np.linalg.pinv(M.T @ M)[j, j]) * s2 * n / effective_samples(r)
    return float(value / np.sqrt(var)) if var > 0 else float("inf")


class OffsetCheck:
    """Hooks for an offset fitted with ``extra["t"]``: its t per fold, combined on the held-out check."""

    def predict(self, fitted, seg):
        return predict_state(seg, fitted.effects, refine=True)[0], {"offset_t": fitted.extra.get("t", np.inf)}

    def held_out_check(self, facts):
        # the folds are independent: their t values add to a standard normal over sqrt(folds)
        ts = [f["offset_t"] for f in facts if "offset_t" in f]
        z = float(np.sum(ts) / np.sqrt(len(ts))) if ts else np.inf
        if abs(z) < OFFSET_Z:
            return (f"the offset does not stand out from the noise's slow wander (combined t = {z:.2f}, "
                    f"|t| < {OFFSET_Z} with Bartlett's effective samples)")
        return ""
