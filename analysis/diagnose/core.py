"""``diagnose``: locate the mismatch, name the physics left out, model it.

Steps (each in its own module):

1. the nominal free run on the whole record, and its residual
   (:mod:`.simulation`, :mod:`.residual`: energy windows, correlations of the
   whitened residual, ``resid``-style tests);
2. blocked cross-validation (:func:`block_spans`): :data:`BLOCKS`
   contiguous blocks over the whole record (the start included; a record
   longer than ``2 MAX_FIT`` is thinned by whole blocks spread over it),
   alternately in two folds; every candidate (:mod:`.candidates`) is fitted
   on one fold and judged on the other, both ways (:mod:`.select`), each
   block with its own fitted initial state for every model alike; no
   candidate decodes latent inputs from the block it is judged on;
3. compositions (:mod:`.compose`): forward selection of up to three
   effects from the best single ones, every step judged on the same
   held-out folds with the same score and rules, then a backward check
   that each kept effect still earns its place;
4. the best eligible candidate or composition, or ``none``, explained in words
   (:mod:`.explain`); ``fit_before`` and ``fit_after`` are both the
   cross-validated held-out fits over all judged blocks. The chosen
   candidate's parameters are then re-estimated on all judged blocks
   (select on held-out data, then refit on all of it); ``x0`` is the chosen
   model's initial state at the record's first sample
   (:func:`.simulation.predict_state` gives the convention).
"""

from __future__ import annotations

import numpy as np

from jitterloop.plant.discretize import delayed_arx_polynomials, discretize
from jitterloop.plant.effects import DeadTime, EffectError, VOCABULARY

from jitterloop.analysis.diagnose.candidates import CANDIDATES, fit_candidate, predict_candidate
from jitterloop.analysis.diagnose.compose import Context, Judged, forward_select, name_of, namespaced, refit_all
from jitterloop.analysis.diagnose.effects import EvidenceContext, Ranges, registered
from jitterloop.analysis.diagnose.effects.base import FORCE_FIT_SAMPLES
from jitterloop.analysis.diagnose.data import Dataset, NominalModel
from jitterloop.analysis.diagnose.explain import explain, explain_composition
from jitterloop.analysis.diagnose.located import located_for
from jitterloop.analysis.diagnose.missing import frols, input_side_regressors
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
from jitterloop.analysis.diagnose.simulation import Segment, fit_percent, join, predict, predict_state

__all__ = ["diagnose", "MAX_FIT", "BLOCKS", "DEFAULT_CANDIDATES", "block_spans"]

#: Samples per fold: a longer record is thinned to ``2 MAX_FIT`` samples in whole blocks.
MAX_FIT = 6000
#: Contiguous blocks of the record, alternately in the two folds of the cross-validation.
BLOCKS = 8

#: The candidates tried by default: every effect of the vocabulary.
DEFAULT_CANDIDATES: tuple[str, ...] = tuple(n for n in VOCABULARY if n != "none")


def _segment(model: NominalModel, data: Dataset, a: int, b: int) -> Segment:
    return Segment(model.plant, data.h, data.u[a:b], data.y[a:b], model.input_delay, float(data.t[a]),
                   extra=tuple(model.effects))


def _denominator(model: NominalModel, h: float, extra_delay: float = 0.0):
    disc = discretize(model.plant, h, model.input_delay + extra_delay)
    a, _ = delayed_arx_polynomials(disc, model.plant.C)
    return a, disc.whole_samples


def block_spans(n: int, blocks: int = BLOCKS, max_samples: int = 2 * MAX_FIT) -> list[tuple[int, int]]:
    """``(start, stop)`` of the contiguous blocks the diagnosis fits and judges.

    A record of at most ``max_samples`` is cut into ``blocks`` equal blocks
    end to end; a longer one is thinned by whole blocks of
    ``max_samples / blocks`` samples spread evenly over it, the first at the
    record's start and the last at its end.

    Examples
    --------
    >>> block_spans(80, blocks=4)
    [(0, 20), (20, 40), (40, 60), (60, 80)]
    >>> block_spans(1000, blocks=2, max_samples=100)
    [(0, 50), (950, 1000)]
    """
    blocks = max(1, min(int(blocks), n // 5))
    if n <= max_samples:
        edges = np.linspace(0, n, blocks + 1).round().astype(int)
        return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]
    bl = max_samples // blocks
    starts = np.linspace(0, n - bl, blocks).round().astype(int)
    return [(int(a), int(a) + bl) for a in starts]


def _sse(r) -> float:
    return float(np.asarray(r) @ np.asarray(r))


def _middle(n: int) -> tuple[int, int]:
    n_est = n // 2
    return max(0, n_est - MAX_FIT), min(n, n_est + MAX_FIT)


def _unexplained(model: NominalModel, data: Dataset, full: Segment, y_model: np.ndarray, rt) -> dict:
    """``{}`` when the model's residual passes both ``resid`` tests; else the tests and the missing terms."""
    if rt.white and rt.independent:
        return {}
    r = data.y - y_model
    disc = discretize(model.plant, data.h, model.input_delay)
    d = disc.whole_samples
    frac = discretize(model.plant, data.h, model.input_delay - d * data.h) if d else disc
    a, b = delayed_arx_polynomials(frac, model.plant.C)
    regs = input_side_regressors(data.u, y_model, data.h, b, a, d)
    base = np.column_stack([np.ones(len(data)), full.free(model.plant)])
    terms = frols(r, regs, base=base)
    return {"white": bool(rt.white), "independent": bool(rt.independent), "acf_outside": rt.acf_outside,
            "xcf_outside": rt.xcf_outside, "terms": [{"term": t.term, "err": t.err} for t in terms]}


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
    # refine: a model file's own force effect (an exported friction) needs its x0 from the hybrid simulation,
    # exactly as a candidate with that effect gets it (a no-op for a linear model)
    y_nom = predict_state(full, refine=True)[0]
    res = data.y - y_nom
    a_nom, d_nom = _denominator(model, h)
    e = innovations(res, a_nom)
    windows = energy_windows(data.t, res)
    located = located_windows(windows)
    # level and velocity of the simulated (noise-free) output: the measured one shares the residual's noise
    corr = signal_correlations(e, data.u, y_nom, max_lag=d_nom + len(a_nom) + 1)
    rtest = resid_test(res, data.u)
    # 2. blocked cross-validation: contiguous blocks spread over the whole record (the start included),
    # alternately in two folds; each fold's candidates are fitted on the other fold and judged on it
    spans = block_spans(n)
    blocks = [_segment(model, data, a, b) for a, b in spans]
    folds = [join(blocks[i::2]) for i in range(2)]
    judged = join([folds[0], folds[1]] if len(blocks) > 1 else blocks)
    y_judged = np.concatenate([f.y for f in folds])
    y0_folds = [predict_state(f, refine=True)[0] for f in folds]
    fold_sse0 = [_sse(f.y - y) for f, y in zip(folds, y0_folds)]
    y0_val = np.concatenate(y0_folds)
    r0_val = y_judged - y0_val
    sse0 = float(r0_val @ r0_val)
    n_eff = effective_samples(r0_val)
    fit_before = fit_percent(y_judged, y0_val)
    fitted = {}
    results = []
    hetero_p = 1.0
    for name in candidates:
        hooks = registered(name)
        fits = [fit_candidate(name, folds[1 - i]) for i in range(2)]
        if progress is not None:
            progress(name)
        if any(f is None for f in fits):
            continue
        try:
            outs = [hooks.predict(fits[i], folds[i]) for i in range(2)]
        except (EffectError, np.linalg.LinAlgError, ValueError):
            continue  # the fitted model cannot run on the other fold (diverges): not a candidate
        parts = [o[0] for o in outs]
        # a latent-input candidate credits its held-out marginal likelihood as an equivalent SSE
        own = [o[1].get("held_out_sse") for o in outs]
        yv = np.concatenate(parts)
        rv = y_judged - yv
        if not np.all(np.isfinite(rv)):
            continue
        sse = hooks.held_out_sse(fits[0], float(rv @ rv) if None in own else sum(own), sse0, rv.size)
        sc = score(sse0, sse, hooks.complexity(fits[0], {}), n_eff)
        eligible, note = True, ""
        check = hooks.held_out_check([o[1] for o in outs])  # a candidate's own held-out model check
        if sse > (1.0 - MIN_GAIN) * sse0:
            note = f"removes less than {100 * MIN_GAIN:.0f} % of the residual energy"
        elif check:
            note = check
        elif len(blocks) > 1:
            # a real effect improves both folds; one that helps one fold and hurts the other fits noise
            fold_sse = [_sse(folds[i].y - parts[i]) if own[i] is None else own[i] for i in range(2)]
            worse = [i for i in range(2)
                     if hooks.held_out_sse(fits[i], fold_sse[i], fold_sse0[i], folds[i].n) > fold_sse0[i]]
            if worse:
                note = "improves one fold of the cross-validation and worsens the other"
        fitted[name] = (fits[0], yv)
        results.append([name, fits[0], fit_percent(y_judged, yv), sc, eligible, note, fits, sse,
                        [_sse(f.y - p) for f, p in zip(folds, parts)]])
    # evidence for telling a variable delay from a constant one, from the first fitted delay candidate
    delayed = [fitted[r[0]][0] for r in results if registered(r[0]).delay_evidence]
    if delayed:
        tau = registered(delayed[0].effect).delay_of(delayed[0])
        both = _segment(model, data, *_middle(n))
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
    ranges = Ranges.of(data.u, data.y, h)
    rows = []
    implausible = []
    singles = {}
    for r in results:
        hooks = registered(r[0])
        ok, why = hooks.evidence(r[1], ctx)
        if not ok:
            r[4], r[5] = False, why
        bad = hooks.implausible(r[1].parameters, ranges)
        if bad:
            # not physical: never reported as a finding (issue 11 item 6); the explanation says why
            r[4], r[5] = False, f"implausible: {bad}"
            if np.isfinite(r[3]) and r[3] > 0:
                implausible.append((r[0], bad))
        s = r[3]
        # evidence bonuses count only for a candidate that already pays its way
        if r[4] and not r[5] and np.isfinite(s) and s > 0:
            s = s + hooks.bonus(ctx)
        rows.append(CandidateResult(r[0], dict(r[1].parameters), r[2], s, r[4], r[5]))
        singles[r[0]] = Judged((r[0],), [[f] for f in r[6]], r[8], r[7], r[2], s, r[4], r[5],
                               steps=[(r[0], r[2], s)])
    cands = rank(rows)
    best = next((c for c in cands if c.eligible and c.score > 0 and not c.note), None)
    chosen = None
    if best is not None and len(blocks) > 1:
        # compositions (issue 11 item 1): forward selection from the best single effect, judged like it
        cctx = Context(folds, y_judged, fold_sse0, sse0, n_eff, ctx, ranges,
                       {n: [m[0] for m in j.fits] for n, j in singles.items()}, singles)
        addable = [c.effect for c in cands if c.eligible and np.isfinite(c.score)]
        chosen, tried = forward_select(best.effect, addable, cctx)
        for j in tried:
            ok, note = j.eligible, j.note
            if j is not chosen and ok and j.score >= chosen.score:
                # scored higher only through a member that fails the step rules: ranked after the findings
                ok, note = False, (f"not kept: a member does not pay its way (each must remove {100 * MIN_GAIN:.0f} % "
                                   "of the nominal residual energy and improve both folds)")
            rows.append(CandidateResult(name_of(j.names), namespaced(j.members), j.fit, j.score, ok, note))
        cands = rank(rows)
        if len(chosen.names) > 1:
            best = next(c for c in cands if c.effect == name_of(chosen.names))
        else:
            best = next(c for c in cands if c.effect == chosen.names[0])
    twin = None
    if best is not None and "+" not in best.effect:
        # a tie the data cannot break (equal predictions): name the effect the other is the same as, and say so
        for c in cands:
            if c is best or "+" in c.effect or not (c.eligible and not c.note):
                continue
            pair = {registered(best.effect).same_as, registered(c.effect).same_as}
            if (c.effect in pair or best.effect in pair) and abs(c.score - best.score) <= 1e-6 * max(1.0, abs(best.score)):
                if registered(best.effect).same_as == c.effect:
                    best, c = c, best
                twin = c
                break
    if best is not None:
        cands = [best] + [c for c in cands if c is not best]  # the chosen candidate ranks first
    evidence_kwargs = dict(windows=tuple(windows), correlations=corr, resid=rtest, hetero_p=hetero_p,
                           lattice=lattice_step(data.y), n_eff=n_eff)
    first = blocks[0]
    if best is None:
        ev = Evidence(resid_after=None, **evidence_kwargs)
        rejected = cands[0] if cands else None
        unexplained = _unexplained(model, data, full, y_nom, rtest)
        text = explain("none", {}, fit_before, fit_before, ev, located, h, best_rejected=rejected,
                       implausible=implausible, unexplained=unexplained)
        x0 = predict_state(first)[1]
        return Diagnosis(False, "none", {}, text, tuple(located), fit_before, fit_before, tuple(cands), ev,
                         tuple(full.base_effects()), data.t, data.u, data.y, y_nom, y_nom, spans[0][1],
                         x0=tuple(float(v) for v in x0), unexplained=unexplained)
    if chosen is not None and len(chosen.names) > 1:
        return _composition(chosen, model, data, full, first, judged, located, fit_before, evidence_kwargs,
                            tuple(cands), y_nom, spans, implausible)
    f, yv = fitted[best.effect]
    # selected on held-out blocks; the parameters are then re-estimated on all the judged blocks (select on
    # held-out data, then refit on all of it); fit_after stays the cross-validated held-out fit
    hooks = registered(best.effect)
    f = hooks.refit(f, full if hooks.contiguous_refit and full.n <= FORCE_FIT_SAMPLES else judged)
    params = dict(f.parameters)
    y_aug, _ = predict_candidate(f, full)
    # a latent-loss model's state is reported with no command of the first block taken as lost
    x0 = predict_state(first, f.effects, refine=True, lost=np.zeros(first.n, bool))[1]
    ev = Evidence(resid_after=resid_test(data.y - y_aug, data.u), **evidence_kwargs)
    unexplained = _unexplained(model, data, full, y_aug, ev.resid_after)
    text = explain(best.effect, params, fit_before, best.fit, ev, located, h, implausible=implausible,
                   unexplained=unexplained)
    if twin is not None:
        text += (f" {twin.effect} ({registered(twin.effect).size(twin.parameters, h)}) fits identically: with every "
                 f"block's initial state fitted the data cannot tell it from {best.effect}.")
    # located: where the chosen effect acts when it is intermittent, else the residual's energy windows
    acts = located_for([registered(best.effect)], f, full, data.t, res)
    return Diagnosis(True, best.effect, params, text, tuple(located if acts is None else acts), fit_before, best.fit,
                     tuple(cands), ev, tuple(full.base_effects()) + tuple(f.effects), data.t, data.u, data.y,
                     y_nom, y_aug, spans[0][1], x0=tuple(float(v) for v in x0), unexplained=unexplained,
                     chosen=((best.effect, params),))


def _composition(chosen, model, data, full, first, judged, located, fit_before, evidence_kwargs, cands, y_nom,
                 spans, implausible) -> Diagnosis:
    """The answer for a composition: members re-estimated on all judged blocks, ordered by contribution."""
    members = refit_all(chosen.members, judged)  # selected on held-out data, then refit on all of it
    effects = tuple(e for m in members for e in m.effects)  # simulation order: the selection order
    y_aug = predict_state(full, effects, refine=True)[0]
    x0 = predict_state(first, effects, refine=True)[1]
    ev = Evidence(resid_after=resid_test(data.y - y_aug, data.u), **evidence_kwargs)
    unexplained = _unexplained(model, data, full, y_aug, ev.resid_after)
    order = sorted(range(len(members)), key=lambda i: -chosen.contributions.get(members[i].effect, 0.0))
    ranked = tuple((members[i].effect, dict(members[i].parameters)) for i in order)
    text = explain_composition(ranked, chosen, fit_before, ev, located, data.h, implausible=implausible,
                               unexplained=unexplained)
    top, params = ranked[0]
    # located: where the intermittent members act (all effects simulated together), else the energy windows
    acts = located_for([registered(m.effect) for m in members], effects, full, data.t, data.y - y_nom)
    located = located if acts is None else acts
    return Diagnosis(True, top, params, text, tuple(located), fit_before, chosen.fit, cands, ev,
                     tuple(full.base_effects()) + effects, data.t, data.u, data.y, y_nom, y_aug, spans[0][1],
                     x0=tuple(float(v) for v in x0), unexplained=unexplained, chosen=ranked)
