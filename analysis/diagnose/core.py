"""``diagnose``: locate the mismatch, name the physics left out, model it.

Steps (each in its own module):

1. the nominal free run on the whole record, and its residual
   (:mod:`.simulation`, :mod:`.residual`: energy windows, correlations of the
   whitened residual, ``resid``-style tests);
2. the record split in two: the first half fits every candidate
   (:mod:`.candidates`), the second half judges it (:mod:`.select`); both
   parts at most :data:`MAX_FIT` samples, so a long record costs the
   residual analysis only;
3. the best eligible candidate, or ``none``, explained in words
   (:mod:`.explain`); ``fit_before`` and ``fit_after`` are both measured on
   the held-out half. A chosen ``packet_loss`` reports its rate re-estimated
   on the whole record (select on held-out data, then refit the parameter on
   all of it); ``fit_after`` stays the held-out fit of the estimation-half
   model.
"""

from __future__ import annotations

import numpy as np

from jitterloop.plant.discretize import delayed_arx_polynomials, discretize
from jitterloop.plant.effects import DeadTime, VOCABULARY

from jitterloop.analysis.diagnose.candidates import CANDIDATES, fit_candidate, predict_candidate
from jitterloop.analysis.diagnose.effects import EvidenceContext, registered
from jitterloop.analysis.diagnose.data import Dataset, NominalModel
from jitterloop.analysis.diagnose.explain import explain
from jitterloop.analysis.diagnose.residual import (
    effective_samples,
    energy_windows,
    heteroscedasticity,
    innovations,
    lattice_step,
    located_windows,
    resid_test,
    signal_correlations,
)
from jitterloop.analysis.diagnose.result import CandidateResult, Diagnosis, Evidence
from jitterloop.analysis.diagnose.select import MIN_GAIN, rank, score
from jitterloop.analysis.diagnose.simulation import Segment, fit_percent, predict

__all__ = ["diagnose", "MAX_FIT", "DEFAULT_CANDIDATES"]

#: Samples per part (estimation, validation) used for fitting candidates.
MAX_FIT = 6000

#: The candidates tried by default: every effect of the vocabulary.
DEFAULT_CANDIDATES: tuple[str, ...] = tuple(n for n in VOCABULARY if n != "none")


def _segment(model: NominalModel, data: Dataset, a: int, b: int) -> Segment:
    return Segment(model.plant, data.h, data.u[a:b], data.y[a:b], model.input_delay, float(data.t[a]))


def _denominator(model: NominalModel, h: float, extra_delay: float = 0.0):
    disc = discretize(model.plant, h, model.input_delay + extra_delay)
    a, _ = delayed_arx_polynomials(disc, model.plant.C)
    return a, disc.whole_samples


def diagnose(data: Dataset, model: NominalModel, candidates=DEFAULT_CANDIDATES, progress=None) -> Diagnosis:
    """Diagnose the mismatch between ``data`` and the nominal ``model``.

    Parameters
    ----------
    data : Dataset
    model : NominalModel
    candidates : sequence of str
        Effect names to try (default: the whole vocabulary).
    progress : callable, optional
        ``progress(name)`` after each candidate (a progress bar hook).

    Returns
    -------
    Diagnosis
    """
    n = len(data)
    if n < 40:
        raise ValueError(f"{data.source}: expected at least 40 samples to diagnose, got {n}")
    unknown = [c for c in candidates if c not in CANDIDATES]
    if unknown:
        raise ValueError(f"unknown candidate(s) {', '.join(unknown)}; valid: {', '.join(CANDIDATES)}")
    h = data.h
    # 1. nominal free run and residual analysis on the whole record
    full = _segment(model, data, 0, n)
    y_nom = predict(full)
    res = data.y - y_nom
    a_nom, d_nom = _denominator(model, h)
    e = innovations(res, a_nom)
    windows = energy_windows(data.t, res)
    located = located_windows(windows)
    # level and velocity of the simulated (noise-free) output: the measured one shares the residual's noise
    corr = signal_correlations(e, data.u, y_nom, max_lag=d_nom + len(a_nom) + 1)
    rtest = resid_test(res, data.u)
    # 2. estimation and validation parts
    n_est = n // 2
    est = _segment(model, data, max(0, n_est - MAX_FIT), n_est)
    val = _segment(model, data, n_est, min(n, n_est + MAX_FIT))
    y0_val = predict(val)
    r0_val = val.y - y0_val
    sse0 = float(r0_val @ r0_val)
    n_eff = effective_samples(r0_val)
    fit_before = fit_percent(val.y, y0_val)
    fitted = {}
    results = []
    hetero_p = 1.0
    for name in candidates:
        hooks = registered(name)
        f = fit_candidate(name, est)
        if progress is not None:
            progress(name)
        if f is None:
            continue
        yv, facts = hooks.predict(f, val)
        rv = val.y - yv
        sse = hooks.held_out_sse(f, float(rv @ rv), sse0, val.n)
        sc = score(sse0, sse, hooks.complexity(f, facts), n_eff)
        eligible, note = True, ""
        if sse > (1.0 - MIN_GAIN) * sse0:
            note = f"removes less than {100 * MIN_GAIN:.0f} % of the residual energy"
        fitted[name] = (f, yv)
        results.append([name, f, fit_percent(val.y, yv), sc, eligible, note])
    # evidence for telling a variable delay from a constant one, from the first fitted delay candidate
    delayed = [fitted[r[0]][0] for r in results if registered(r[0]).delay_evidence]
    if delayed:
        tau = registered(delayed[0].effect).delay_of(delayed[0])
        both = _segment(model, data, max(0, n_est - MAX_FIT), min(n, n_est + MAX_FIT))
        rb = both.y - predict(both, (DeadTime(tau),))
        a_d, d_d = _denominator(model, h, tau)
        du = np.diff(both.u, prepend=both.u[0])
        order = len(a_d) - 1
        # the test runs on the plain output-error residual of the mean-delay model: under white measurement
        # noise it is white already, while its A(q)-filtered innovations are an MA process whose whitening
        # (an estimated MA inverse) lost the weak variation of the second-order plant (p 0.007-0.35 there,
        # against 7e-5-0.05 on the plain residual; docs/diagnosis.md)
        if float(rb @ rb) > 1e-20 * float(both.y @ both.y):  # an exact fit has no variance to test
            hetero_p = heteroscedasticity(rb, du, list(range(1 + d_d, 2 + order + d_d)), ma_order=0)
    ctx = EvidenceContext(h, hetero_p, n_eff)
    rows = []
    for r in results:
        hooks = registered(r[0])
        ok, why = hooks.evidence(r[1], ctx)
        if not ok:
            r[4], r[5] = False, why
        s = r[3]
        # evidence bonuses count only for a candidate that already pays its way
        if r[4] and not r[5] and np.isfinite(s) and s > 0:
            s = s + hooks.bonus(ctx)
        rows.append(CandidateResult(r[0], dict(r[1].parameters), r[2], s, r[4], r[5]))
    cands = rank(rows)
    best = next((c for c in cands if c.eligible and c.score > 0 and not c.note), None)
    if best is not None:
        cands = [best] + [c for c in cands if c is not best]  # the chosen candidate ranks first
    evidence_kwargs = dict(windows=tuple(windows), correlations=corr, resid=rtest, hetero_p=hetero_p,
                           lattice=lattice_step(data.y), n_eff=n_eff)
    if best is None:
        ev = Evidence(resid_after=None, **evidence_kwargs)
        rejected = cands[0] if cands else None
        text = explain("none", {}, fit_before, fit_before, ev, located, h, best_rejected=rejected)
        return Diagnosis(False, "none", {}, text, tuple(located), fit_before, fit_before, tuple(cands), ev,
                         tuple(full.base_effects()), data.t, data.u, data.y, y_nom, y_nom, n_est)
    f, yv = fitted[best.effect]
    # selected on the held-out half; an effect may then re-estimate its parameters on the estimation and
    # validation parts together (packet_loss: twice the observable commands); fit_after stays the held-out
    # fit of the estimation-half model
    f = registered(best.effect).refit(f, _segment(model, data, max(0, n_est - MAX_FIT), min(n, n_est + MAX_FIT)))
    params = dict(f.parameters)
    y_aug, _ = predict_candidate(f, full)
    ev = Evidence(resid_after=resid_test(data.y - y_aug, data.u), **evidence_kwargs)
    text = explain(best.effect, params, fit_before, best.fit, ev, located, h)
    return Diagnosis(True, best.effect, params, text, tuple(located), fit_before, best.fit,
                     tuple(cands), ev, tuple(full.base_effects()) + tuple(f.effects), data.t, data.u, data.y,
                     y_nom, y_aug, n_est)
