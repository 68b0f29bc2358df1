"""The table of generated compositions: two effects concealed at once (for docs/diagnosis.md).

``python -m jitterloop.analysis.diagnose.table_compositions [SEEDS] [PAIR,PAIR,...]`` diagnoses every
pair of :data:`..cases.PAIRS` (or the pairs given) x plants x open/closed loop x seeds 0..SEEDS-1 and
prints a Markdown table: per pair, how often both members were named, how often one (which), the
median relative error of each member's main parameter (over the cases that named it), the median
held-out fit before -> after and what was named instead.

What a diagnosis named is read from its ``OUT.json`` object: the list ``effects`` of
``{"effect", "parameters"}`` when the diagnosis has one (compositions), else the single ``effect``
(``none`` names nothing), so the table runs against either.
"""

from __future__ import annotations

import sys
from collections import Counter

import numpy as np

from jitterloop.plant.effects import effect_class

from jitterloop.analysis.diagnose.cases import PAIRS, PLANTS, generate_case, members_of
from jitterloop.analysis.diagnose.core import DEFAULT_CANDIDATES, diagnose

__all__ = ["named_effects", "parameter_error", "composition_rows", "composition_table"]


def named_effects(d) -> list[dict]:
    """``[{"effect", "parameters"}, ...]`` a diagnosis named, largest contributor first.

    The JSON list ``effects`` when the diagnosis reports one; otherwise its single
    ``effect`` (nothing for ``none``).
    """
    js = d.to_dict()
    listed = js.get("effects")
    if isinstance(listed, list) and all(isinstance(e, dict) and "effect" in e for e in listed):
        return [{"effect": e["effect"], "parameters": dict(e.get("parameters") or {})}
                for e in listed if e["effect"] != "none"]
    if js["effect"] == "none":
        return []
    return [{"effect": js["effect"], "parameters": dict(js["parameters"])}]


def parameter_error(effect: str, found: dict, true: dict) -> float:
    """Relative error of ``effect``'s main parameter (:attr:`Effect.main`) in ``found`` against ``true``."""
    main = effect_class(effect).main
    return abs(float(found[main]) - float(true[main])) / abs(float(true[main]))


def composition_rows(seeds=(0,), pairs=PAIRS, plants=tuple(PLANTS), loops=("open", "closed"),
                     candidates=DEFAULT_CANDIDATES, progress=None) -> list[dict]:
    """Diagnose every generated composition case; one dict per case.

    Keys: ``case``, ``pair``, ``members`` (the two true names), ``named`` (names the diagnosis gave, in its
    order), ``errors`` (``{member: relative error of its main parameter}`` for the named members),
    ``fit_before``, ``fit_after``, ``nominal_fit``; a case the generator cannot build (the pair drives the
    loop unstable) has ``skipped`` with the reason instead.
    """
    rows = []
    for seed in seeds:
        for pair in pairs:
            for plant in plants:
                for loop in loops:
                    try:
                        c = generate_case(pair, plant, loop, seed)
                    except ValueError as exc:
                        rows.append({"case": f"{pair}-{plant}-{loop}-s{seed}", "pair": pair,
                                     "members": members_of(pair), "skipped": str(exc)})
                        continue
                    d = diagnose(c.data, c.model, candidates=candidates)
                    named = named_effects(d)
                    truth = dict(c.members)
                    errors = {e["effect"]: parameter_error(e["effect"], e["parameters"], truth[e["effect"]])
                              for e in named if e["effect"] in truth}
                    rows.append({"case": c.name, "pair": pair, "members": members_of(pair),
                                 "named": [e["effect"] for e in named], "errors": errors,
                                 "fit_before": d.fit_before, "fit_after": d.fit_after, "nominal_fit": c.nominal_fit})
                    if progress is not None:
                        progress(rows[-1])
    return rows


def composition_table(rows) -> str:
    """Markdown table of :func:`composition_rows` (skipped cases are counted in the first column's total)."""
    out = ["| pair | both named | one named (which) | median param. error (each member) "
           "| median fit before -> after (held-out) | named instead |",
           "| --- | --- | --- | --- | --- | --- |"]
    for pair in dict.fromkeys(r["pair"] for r in rows):
        rs = [r for r in rows if r["pair"] == pair and "skipped" not in r]
        skipped = sum(1 for r in rows if r["pair"] == pair and "skipped" in r)
        a, b = members_of(pair)
        both = sum(1 for r in rs if a in r["named"] and b in r["named"])
        one = Counter(m for r in rs for m in (a, b) if m in r["named"] and not (a in r["named"] and b in r["named"]))
        n_one = sum(one.values())
        which = f"{n_one}/{len(rs)}" + (f" ({', '.join(f'{m} {k}' for m, k in one.items())})" if n_one else "")
        errs = []
        for m in (a, b):
            e = [r["errors"][m] for r in rs if m in r["errors"]]
            errs.append(f"{m} {100 * np.median(e):.1f} %" if e else f"{m} -")
        if rs:
            fits = f"{np.median([r['fit_before'] for r in rs]):.1f} -> {np.median([r['fit_after'] for r in rs]):.1f}"
        else:
            fits = "-"
        instead = Counter(n for r in rs for n in r["named"] if n not in (a, b))
        instead.update("none" for r in rs if not r["named"])
        inst = ", ".join(f"{n} {k}" for n, k in sorted(instead.items(), key=lambda kv: (-kv[1], kv[0]))) or "-"
        total = f"{both}/{len(rs)}" + (f" ({skipped} not generated)" if skipped else "")
        out.append(f"| {pair} | {total} | {which} | {'; '.join(errs)} | {fits} | {inst} |")
    return "\n".join(out)


if __name__ == "__main__":  # pragma: no cover - a documentation script
    seeds = range(int(sys.argv[1])) if len(sys.argv) > 1 else (0,)
    pairs = tuple(sys.argv[2].split(",")) if len(sys.argv) > 2 else PAIRS
    rows = composition_rows(seeds, pairs, progress=lambda r: print(r, file=sys.stderr, flush=True))
    print(composition_table(rows))
