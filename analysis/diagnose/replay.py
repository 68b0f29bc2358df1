"""The fit of a model file on a record, as the diagnosis measures it (``jitterloop replay``).

So anyone can check a reported ``fit_after``: three numbers for a model
file (plant, its ``[[effects]]``, its ``[initial_state]``) on a record.

``fit_held_out``
    The blocked cross-validation of :func:`..core.diagnose`: the same
    blocks and folds, the file's effects re-fitted on one fold (by their
    diagnosis hooks, from the plain plant) and judged on the other, each
    block with its own fitted initial state. This is the number ``diagnose``
    reports as ``fit_after`` for a diagnosis whose chosen effect the file
    holds (the exported model of a single effect), and its ``fit_before``
    for a file without effects. A held-out fit measures a model *structure*
    on data its parameters did not see, so the file's parameter values do
    not enter it; ``None`` when the file holds more than one effect (a
    composition's cross-validated refit is not reproduced here).
``fit_blocks``
    The file's model with its parameters as they are, on the same judged
    blocks, each block with its own initial state: what ``diagnose`` reports
    as ``fit_before`` when the file is given as the nominal model.
``fit``
    The whole-record free run with the file's parameters, one initial state
    fitted on the whole record (refined on the hybrid simulation for a force
    effect); ``fit_file_x0`` the same from the file's own ``x0``.
"""

from __future__ import annotations

import numpy as np

from jitterloop.plant.effects import DeadTime, EffectError, simulate

from jitterloop.analysis.diagnose.candidates import fit_candidate
from jitterloop.analysis.diagnose.core import block_spans
from jitterloop.analysis.diagnose.data import Dataset, NominalModel
from jitterloop.analysis.diagnose.effects import registered
from jitterloop.analysis.diagnose.simulation import Segment, fit_percent, join, predict, predict_state

__all__ = ["replay_fits"]


def _folds(model: NominalModel, data: Dataset, extra) -> list[Segment]:
    """The two folds of :func:`..core.diagnose`'s blocked cross-validation (alternate blocks)."""
    blocks = [Segment(model.plant, data.h, data.u[a:b], data.y[a:b], model.input_delay, float(data.t[a]),
                      extra=tuple(extra)) for a, b in block_spans(len(data))]
    if len(blocks) < 2:
        raise ValueError(f"{data.source}: expected at least 10 samples to replay, got {len(data)}")
    return [join(blocks[i::2]) for i in range(2)]


def _held_out(model: NominalModel, data: Dataset) -> float | None:
    """The cross-validated held-out fit of the file's structure (module docstring)."""
    if len(model.effects) > 1:
        return None
    folds = _folds(model, data, ())
    y = np.concatenate([f.y for f in folds])
    if not model.effects:
        return fit_percent(y, np.concatenate([predict(f) for f in folds]))
    name = model.effects[0].name
    hooks = registered(name)
    fits = [fit_candidate(name, folds[1 - i]) for i in range(2)]
    if any(f is None for f in fits):
        return None
    try:
        parts = [hooks.predict(fits[i], folds[i])[0] for i in range(2)]
    except (EffectError, np.linalg.LinAlgError, ValueError):
        return None
    return fit_percent(y, np.concatenate(parts))


def replay_fits(data: Dataset, model: NominalModel) -> dict:
    """``{"fit", "x0", "fit_blocks", "fit_held_out"[, "fit_file_x0"]}`` of ``model`` on ``data`` (module docstring).

    Also ``"y_fit"``, the whole-record free run (for a plot).

    Raises
    ------
    ValueError
        When the record is too short or the file's ``x0`` does not fit the model's state.
    """
    whole = Segment(model.plant, data.h, data.u, data.y, model.input_delay, float(data.t[0]), extra=model.effects)
    y_fit, x0 = predict_state(whole, refine=True)
    folds = _folds(model, data, model.effects)
    y_judged = np.concatenate([f.y for f in folds])
    out = {"fit": fit_percent(data.y, y_fit), "x0": [float(v) for v in x0],
           "fit_blocks": fit_percent(y_judged, np.concatenate([predict(f) for f in folds])),
           "fit_held_out": _held_out(model, data), "y_fit": y_fit}
    if model.x0:
        eff = ([DeadTime(model.input_delay)] if model.input_delay > 0 else []) + list(model.effects)
        try:
            y_file = simulate(model.plant, data.h, data.u, eff, x0=np.asarray(model.x0), u_init=float(data.u[0])).y
        except ValueError as exc:
            raise ValueError(f"{model.source}: initial_state.x0 does not fit the model's state ({exc})") from None
        out["fit_file_x0"] = fit_percent(data.y, y_file)
    return out
