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

from jitterloop.analysis.diagnose.candidates import CANDIDATES, fit_candidate, predict_candidate, refit_loss_rate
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
from jitterloop.analysis.diagnose.select import HETERO_P, MIN_GAIN, TIE, rank, score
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
        f = fit_candidate(name, est)
        if progress is not None:
            progress(name)
        if f is None:
            continue
        yv, facts = predict_candidate(f, val)
        rv = val.y - yv
        sse = float(rv @ rv)
        k = f.n_params + (0.5 * facts.get("lost", 0) if name == "packet_loss" else 0)
        if name == "quantization":
            # the rounding error (variance step^2 / 12) is explained once the quantiser is known
            sse = min(sse, max(sse0 - val.n * f.parameters["step"] ** 2 / 12.0, 1e-12 * sse0))
        sc = score(sse0, sse, k, n_eff)
        eligible, note = True, ""
        if sse > (1.0 - MIN_GAIN) * sse0:
            note = f"removes less than {100 * MIN_GAIN:.0f} % of the residual energy"
        fitted[name] = (f, yv)
        results.append([name, f, fit_percent(val.y, yv), sc, eligible, note])
    # evidence for telling a variable delay from a constant one
    if "variable_delay" in fitted or "dead_time" in fitted:
        f = fitted.get("variable_delay", fitted.get("dead_time"))[0]
        tau = f.parameters.get("tau_mean", f.parameters.get("delay", 0.0))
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
    for row in results:
        name, f = row[0], row[1]
        if name == "variable_delay" and hetero_p >= HETERO_P:
            row[4], row[5] = False, ("no delay variation: the output error's variance does not grow with du^2 "
                                     f"(p = {hetero_p:.2g})")
        if name == "dead_time" and hetero_p < HETERO_P and f.parameters["delay"] < h:
            row[4], row[5] = False, f"delay varies: the output error's variance grows with du^2 (p = {hetero_p:.2g})"
    bonus = TIE * np.log(n_eff)
    rows = []
    for r in results:
        s = r[3]
        # the delay-variation evidence (output error variance growing with du^2) is worth
        # TIE ln(n_eff): a short lag fits like a short delay, and this decides
        # near ties; it counts only for a candidate that already pays its way
        if r[0] == "variable_delay" and r[4] and not r[5] and np.isfinite(s) and s > 0:
            s = s + bonus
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
    params = dict(best.parameters)
    if best.effect == "packet_loss":
        # selected on the held-out half; the reported rate is then re-estimated on the whole record
        # (estimation + validation parts), twice the observable commands; fit_after stays the held-out
        # fit of the estimation-half model
        f = refit_loss_rate(f, _segment(model, data, max(0, n_est - MAX_FIT), min(n, n_est + MAX_FIT)))
        params = dict(f.parameters)
    y_aug, _ = predict_candidate(f, full)
    ev = Evidence(resid_after=resid_test(data.y - y_aug, data.u), **evidence_kwargs)
    text = explain(best.effect, params, fit_before, best.fit, ev, located, h)
    return Diagnosis(True, best.effect, params, text, tuple(located), fit_before, best.fit,
                     tuple(cands), ev, tuple(full.base_effects()) + tuple(f.effects), data.t, data.u, data.y,
                     y_nom, y_aug, n_est)
