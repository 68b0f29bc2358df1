"""The per-effect table on the generator's own cases (for docs/diagnosis.md).

``python -m jitterloop.analysis.diagnose.table [SEEDS]`` prints a Markdown table: per
effect, the share named correctly, the median relative error of the main
parameter (named cases only), the median held-out fit before and after.
``python -m jitterloop.analysis.diagnose.table located [SEEDS]`` prints the
precision and recall of ``located`` for the intermittent effects against
the true active samples (:func:`located_rows`, :func:`located_table`).
"""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np

from jitterloop.plant.effects import AsymmetricFriction, CoulombFriction, EffectStepper, effect_class, make_effect
from jitterloop.plant.lti import LtiPlant

from jitterloop.analysis.diagnose.cases import CASE_EFFECTS, PLANTS, Case, generate_case
from jitterloop.analysis.diagnose.cases import _open_input, _reference, _run
from jitterloop.analysis.diagnose.core import diagnose
from jitterloop.analysis.diagnose.data import dataset_from_arrays
from jitterloop.analysis.diagnose.effects import registered
from jitterloop.analysis.diagnose.located import interval_mask, located_counts, located_for, precision_recall
from jitterloop.analysis.diagnose.simulation import Segment, fit_percent, predict

__all__ = ["case_rows", "effect_table", "INTERMITTENT", "located_case", "true_run", "true_active", "located_rows",
           "located_table", "loss_footprints", "visible_active", "VISIBLE_SNR"]

#: The intermittent effects, whose ``located`` is where they act (issue 11 item 9).
INTERMITTENT: tuple[str, ...] = ("saturation", "dead_zone", "backlash", "coulomb_friction", "asymmetric_friction",
                                 "packet_loss")


def case_rows(seeds=(0,), effects=CASE_EFFECTS, plants=tuple(PLANTS), loops=("open", "closed")) -> list[dict]:
    """Diagnose every generated case; one dict per case."""
    rows = []
    for seed in seeds:
        for effect in effects:
            for plant in plants:
                for loop in loops:
                    c = generate_case(effect, plant, loop, seed)
                    d = diagnose(c.data, c.model)
                    err = None
                    if effect != "none" and d.effect == effect:
                        main = effect_class(effect).main
                        err = abs(d.parameters[main] - c.parameters[main]) / abs(c.parameters[main])
                    rows.append({"case": c.name, "effect": effect, "named": d.effect, "correct": d.effect == effect,
                                 "param_error": err, "fit_before": d.fit_before, "fit_after": d.fit_after,
                                 "nominal_fit": c.nominal_fit, "noise": c.noise})
    return rows


def effect_table(rows) -> str:
    """Markdown table of :func:`case_rows`."""
    out = ["| effect | named correctly | median param. error | median fit before -> after (held-out) | named instead |",
           "| --- | --- | --- | --- | --- |"]
    for effect in dict.fromkeys(r["effect"] for r in rows):
        rs = [r for r in rows if r["effect"] == effect]
        ok = sum(r["correct"] for r in rs)
        errs = [r["param_error"] for r in rs if r["param_error"] is not None]
        err = f"{100 * np.median(errs):.1f} %" if errs else "-"
        fb = np.median([r["fit_before"] for r in rs])
        fa = np.median([r["fit_after"] for r in rs])
        wrong = sorted({r["named"] for r in rs if not r["correct"]})
        out.append(f"| {effect} | {ok}/{len(rs)} | {err} | {fb:.1f} -> {fa:.1f} | {', '.join(wrong) or '-'} |")
    return "\n".join(out)


def _streams(case: Case) -> tuple[np.ndarray, np.ndarray, int]:
    """The generator's open-loop input, reference and simulation seed of ``case``.

    :func:`..cases.generate_case` draws them first from its seeded stream;
    replaying the same draws gives them back (checked: the open-loop input
    or the closed-loop reference equals the case's own).
    """
    effect = "coulomb_friction" if case.effect == "asymmetric_friction" else case.effect
    num, den, h, _ = PLANTS[case.plant]
    key = CASE_EFFECTS.index(effect) * 1000 + list(PLANTS).index(case.plant) * 100 + (case.loop == "closed") * 10
    rng = np.random.default_rng([case.seed, key])
    n = len(case.data)
    tau_p = float(np.max(1.0 / np.abs(np.real(np.roots(den)))))
    u_open = _open_input(n, h, tau_p, rng)
    ref = _reference(n, h, tau_p, rng)
    rng.choice([-1.0, 1.0])
    rng.uniform(0.03, 0.10)
    sim_seed = int(rng.integers(2**31))
    same = np.array_equal(u_open, case.data.u) if case.loop == "open" else np.array_equal(ref, case.data.r)
    if not same:
        raise ValueError(f"{case.name}: the generator's draws could not be replayed")
    return u_open, ref, sim_seed


def true_run(case: Case, effects=None) -> dict:
    """The true trajectory of a generated case, sample by sample.

    The case's recorded commands through the true effect
    (:class:`jitterloop.plant.effects.EffectStepper`, from rest with 0 held
    before, the generator's simulation seed for the losses): per sample the
    applied value over ``[t_k, t_k + h)``, whether the command arrived, the
    noise-free output and the velocity ``c_v x`` at ``t_k`` and ``t_{k+1}``
    (for friction).
    """
    effects = [make_effect(case.effect, **case.parameters)] if effects is None else list(effects)
    _, _, sim_seed = _streams(case)
    st = EffectStepper(case.model.plant, case.data.h, effects, seed=sim_seed)
    force = next((e for e in effects if e.stage == "force"), None)
    cv = force.velocity_row(st.plant) if force is not None else None
    n = len(case.data)
    applied = np.empty(n)
    arrived = np.empty(n, bool)
    y_clean = np.empty(n)
    vel = np.zeros(n + 1)
    for k, v in enumerate(case.data.u.tolist()):
        y_clean[k] = st.output()
        if cv is not None:
            vel[k] = float(cv @ st.x)
        before = len(st.applied)
        st.command(v)
        arrived[k] = len(st.applied) > before
        applied[k] = st.held
    if cv is not None:
        vel[n] = float(cv @ st.x)
    return {"applied": applied, "arrived": arrived, "y_clean": y_clean, "velocity": vel}


def true_active(case: Case) -> np.ndarray:
    """Where the concealed intermittent effect truly acts, from :func:`true_run`.

    ``saturation``: the applied value differs from the command;
    ``dead_zone``: the applied value is zero; ``backlash``: the command is
    strictly inside the play, ``|u - applied| < width/2`` (the shaft does not
    follow); friction: the true velocity is zero (``|v| <= 1e-9`` of its
    range) at ``t_k`` or ``t_{k+1}`` (sticking); ``packet_loss``: the command
    was lost and the held value differs from it.
    """
    run = true_run(case)
    u = case.data.u
    a = run["applied"]
    if case.effect == "saturation":
        return a != u
    if case.effect == "dead_zone":
        return a == 0.0
    if case.effect == "backlash":
        half = 0.5 * case.parameters["width"]
        return np.abs(u - a) < half - 1e-9 * (half + np.abs(u))
    if case.effect in ("coulomb_friction", "asymmetric_friction"):
        v = run["velocity"]
        zero = np.abs(v) <= 1e-9 * (np.max(np.abs(v)) or 1.0)
        return zero[:-1] | zero[1:]
    if case.effect == "packet_loss":
        return ~run["arrived"] & (a != u)
    raise ValueError(f"{case.effect!r} is not intermittent; expected one of {', '.join(INTERMITTENT)}")


#: A lost command is visible when undoing it alone would move the noise-free output by at least this many
#: noise standard deviations (in the 2-norm over the record).
VISIBLE_SNR = 2.0


def loss_footprints(case: Case) -> np.ndarray:
    """Per command, the 2-norm of the output change that undoing its loss alone would make (0 if it arrived).

    A command ``k`` lost while ``u(k)`` differs from the held value: had it
    arrived, the applied input would be ``u(k)`` over ``k .. j-1`` (``j``
    the next arrival; the losses in between hold it) instead of the held
    ``a(k)``. The output change is that input change through the plant's
    one-sample pulse response (:func:`..effects.packet_loss._pulse_response`),
    every other command as it truly was.
    """
    from jitterloop.analysis.diagnose.effects.packet_loss import _pulse_response

    run = true_run(case)
    u, a, arrived = case.data.u, run["applied"], run["arrived"]
    n = u.size
    seg = Segment(case.model.plant, case.data.h, u, case.data.y, case.model.input_delay)
    g, d = _pulse_response(seg, n)
    nxt = np.full(n + 1, n)
    for k in range(n - 1, -1, -1):
        nxt[k] = k if arrived[k] else nxt[k + 1]
    out = np.zeros(n)
    for k in np.flatnonzero(~arrived & (a != u)).tolist():
        da = np.zeros(n)
        da[k:nxt[k + 1]] = u[k] - a[k]
        dy = np.convolve(da, g)[: max(n - d, 0)]
        out[k] = float(np.linalg.norm(dy))
    return out


def visible_active(case: Case) -> np.ndarray:
    """:func:`true_active`, for ``packet_loss`` only the visible losses (:data:`VISIBLE_SNR`).

    Why: a loss that moves the output by less than the noise is there, but no
    record can show it (even a decoder that knew the plant, the noise and
    every other loss finds under two thirds of all losses in closed loop,
    docs/diagnosis.md); recall is counted over the losses the output shows,
    precision still against every loss that changed the applied input.
    """
    truth = true_active(case)
    if case.effect != "packet_loss":
        return truth
    return truth & (loss_footprints(case) >= VISIBLE_SNR * case.noise_std)


def located_case(effect: str, plant: str = "motor", loop: str = "open", seed: int = 0) -> Case:
    """A generated case of an intermittent effect.

    The generator's own (:func:`..cases.generate_case`) for the effects it
    conceals; ``asymmetric_friction``, which it does not, is built from the
    Coulomb-friction case of the same arguments: the same commands (open
    loop) or reference (closed loop) and the same noise, with
    ``fc_pos = fc`` and ``fc_neg = fc / 2`` (the generator's ratio,
    :meth:`..effects.asymmetric_friction.AsymmetricFrictionHooks.case_parameters`).
    """
    if effect != "asymmetric_friction":
        return generate_case(effect, plant, loop, seed)
    base = generate_case("coulomb_friction", plant, loop, seed)
    fc = base.parameters["fc"]
    noise = base.data.y - true_run(base, [CoulombFriction(fc)])["y_clean"]
    u_open, ref, sim_seed = _streams(base)
    num, den, h, gains = PLANTS[plant]
    p = LtiPlant(num, den)
    params = {"fc_pos": fc, "fc_neg": 0.5 * fc, "viscous": 0.0}
    u, y = _run(p, h, [AsymmetricFriction(**params)], loop, u_open, ref, gains, noise, sim_seed)
    data = dataset_from_arrays(base.data.t, u, y, None if loop == "open" else ref,
                               source=f"case asymmetric_friction-{plant}-{loop}-{seed}")
    return replace(base, name=f"asymmetric_friction-{plant}-{loop}-s{seed}", effect="asymmetric_friction",
                   parameters=params, data=data, nominal_fit=fit_percent(y, predict(Segment(p, h, u, y))))


def located_rows(effects=INTERMITTENT, plants=tuple(PLANTS), loops=("open", "closed"), seeds=(0,),
                 all_candidates: bool = False) -> list[dict]:
    """``located`` against the true active samples, one dict per case.

    Each case is diagnosed with its own effect as the only candidate (or
    with every candidate, ``all_candidates``); where the effect is named,
    the reported intervals are read as samples and counted against
    :func:`true_active` (:func:`..located.located_counts`, +-3 h): ``counts``
    has precision against every active sample and recall over the visible
    ones (:func:`visible_active`: the same for every effect but packet
    loss), ``counts_all`` recall over every active sample too. Where it
    is not (the concealed losses are mostly answered ``none``), ``located``
    is measured as if it had been chosen: the effect fitted on the whole
    record, its ``active`` mask as intervals (``chosen`` is then False).
    """
    rows = []
    for seed in seeds:
        for effect in effects:
            for plant in plants:
                for loop in loops:
                    c = located_case(effect, plant, loop, seed)
                    d = diagnose(c.data, c.model) if all_candidates else diagnose(c.data, c.model, candidates=(effect,))
                    truth = true_active(c)
                    t, h = c.data.t, c.data.h
                    chosen = d.effect == effect
                    if chosen:
                        found = d.located
                    else:
                        hooks = registered(effect)
                        seg = Segment(c.model.plant, h, c.data.u, c.data.y)
                        found = located_for([hooks], hooks.fit(seg), seg, t)
                    mask = interval_mask(found, t, h)
                    every = located_counts(mask, truth)
                    seen = located_counts(mask, visible_active(c))
                    rows.append({"case": c.name, "effect": effect, "named": d.effect, "chosen": chosen,
                                 "counts": every[:2] + seen[2:], "counts_all": every,
                                 "active_share": float(truth.mean()), "intervals": len(found)})
    return rows


def located_table(rows) -> str:
    """Markdown table of :func:`located_rows`: per effect, precision and recall pooled over its cases.

    ``located recall`` is over the visible active samples (:func:`visible_active`), the next column over
    every active one (they differ for ``packet_loss`` only).
    """
    out = ["| effect | cases (named / as if chosen) | active share (median) | located precision | located recall "
           "| recall over every active sample | lowest case (P / R) |",
           "| --- | --- | --- | --- | --- | --- | --- |"]
    for effect in dict.fromkeys(r["effect"] for r in rows):
        rs = [r for r in rows if r["effect"] == effect]
        named = sum(r["chosen"] for r in rs)
        share = np.median([r["active_share"] for r in rs])
        p, rc = precision_recall([r["counts"] for r in rs])
        rc_all = precision_recall([r.get("counts_all", r["counts"]) for r in rs])[1]
        worst = min(rs, key=lambda r: min(precision_recall(r["counts"])))
        wp, wr = precision_recall(worst["counts"])
        out.append(f"| {effect} | {named} / {len(rs) - named} | {100 * share:.1f} % | {p:.2f} | {rc:.2f} | {rc_all:.2f} | "
                   f"{worst['case']}: {wp:.2f} / {wr:.2f} |")
    return "\n".join(out)


if __name__ == "__main__":  # pragma: no cover - a documentation script
    if len(sys.argv) > 1 and sys.argv[1] == "located":
        seeds = range(int(sys.argv[2])) if len(sys.argv) > 2 else (0,)
        rows = located_rows(seeds=seeds)
        for r in rows:
            print(r)
        print(located_table(rows))
        sys.exit(0)
    seeds = range(int(sys.argv[1])) if len(sys.argv) > 1 else (0,)
    rows = case_rows(seeds)
    for r in rows:
        print(r)
    print(effect_table(rows))
