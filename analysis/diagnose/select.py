"""Choosing among candidates on held-out data, and when to say ``none``.

Every candidate is fitted on the estimation part and judged on the
validation part, both against the same nominal free run (``x0`` fitted on
each part for every model alike). With ``SSE0`` and ``SSE`` the validation
sums of squares of the nominal and the candidate, ``k`` its parameters and
``n_eff`` the effective number of independent samples of the nominal
validation residual (:func:`residual.effective_samples`, so coloured noise
counts for less)::

    score = n_eff ln(SSE0 / SSE) - k ln(n_eff)        (BIC on n_eff samples)

A candidate is a mismatch when its score is positive *and* it removes at
least :data:`MIN_GAIN` of the validation residual energy: below that the
noise explains the difference. Evidence can rule a candidate out:

- ``variable_delay`` needs the squared output-error residual of its fitted
  mean-delay model to grow with the squared input increments (Breusch-Pagan,
  ``p < HETERO_P``); ``dead_time`` below one period is ruled out when they do
  (the same mean model, but a constant delay leaves no such trace);
- ``variable_delay`` is scored by its held-out likelihood with the variance
  the random delay adds where the input moves, and ``packet_loss`` by its
  held-out marginal likelihood with the losses integrated out, each as the
  equivalent sum of squares (their modules say how).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MIN_GAIN", "HETERO_P", "score", "rank"]

#: Smallest share of the nominal validation residual energy a candidate must remove.
MIN_GAIN = 0.05
#: Significance of the heteroscedasticity that marks a variable delay. Strict,
#: because it rules ``variable_delay`` in and short dead times out:
#: with the test on the plain output-error residual
#: (:func:`residual.heteroscedasticity`, ``ma_order=0``) the mean-delay misfit
#: of a true actuator lag reached p = 0.0014 on the generator's cases
#: (``actuator_lag-first-open-s0``); the weakest detected variable delay is
#: p = 7e-5 (``second-open-s1``), the missed ones 0.0017-0.05.
HETERO_P = 0.001


def score(sse0: float, sse: float, k: float, n_eff: float) -> float:
    """``n_eff ln(SSE0 / SSE) - k ln(n_eff)``; ``-inf`` for a failed simulation."""
    if not (np.isfinite(sse) and sse > 0):
        return float("-inf") if not np.isfinite(sse) else float("inf")
    return float(n_eff * np.log(sse0 / sse) - k * np.log(n_eff))


def rank(cands):
    """Candidates best first: eligible before ineligible, then by score."""
    return sorted(cands, key=lambda c: (not c.eligible, -c.score if np.isfinite(c.score) else np.inf))
