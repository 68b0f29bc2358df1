"""The candidate library: the registered diagnosis effects, by name.

Each candidate's parameters minimise the free-run *simulation* error on the
estimation data (least squares on ``y - yhat``, ``x0`` re-fitted for every
trial), by closed-form least squares where the model is linear in them
(gain, offset), otherwise by a grid search followed by a bounded Brent /
trust-region refinement from the best grid point (the grid guards against
the local minima of delays and play). Every effect's fit, prediction,
complexity, evidence and words live in its own module of
:mod:`jitterloop.analysis.diagnose.effects`; this module is the by-name
facade the diagnosis and the tests use.
"""

from __future__ import annotations

import numpy as np

from jitterloop.plant.effects import EffectError

from jitterloop.analysis.diagnose.effects import REGISTRY, Fitted, registered
from jitterloop.analysis.diagnose.effects.packet_loss import (
    LossPosterior,
    loss_posteriors,
    loss_rate_ml,
    refit_loss_rate,
)
from jitterloop.analysis.diagnose.simulation import Segment

__all__ = ["Fitted", "CANDIDATES", "fit_candidate", "predict_candidate", "loss_posteriors",
           "loss_rate_ml", "LossPosterior", "refit_loss_rate"]

#: Candidate names -> their fit hook, in the order they are tried.
CANDIDATES = {name: hooks.fit for name, hooks in REGISTRY.items()}


def fit_candidate(name: str, seg: Segment) -> Fitted | None:
    """Fit candidate ``name`` on ``seg``; ``None`` when it does not apply to the data."""
    hooks = registered(name)
    if not hooks.applies(seg):
        return None
    try:
        return hooks.fit(seg)
    except (EffectError, np.linalg.LinAlgError):
        return None  # cannot be combined with the model's own effects (a second force effect...)


def predict_candidate(fitted: Fitted, seg: Segment) -> tuple[np.ndarray, dict]:
    """Free-run prediction of a fitted candidate on another segment.

    Returns the prediction and per-segment facts (decoded losses).
    """
    return registered(fitted.effect).predict(fitted, seg)
