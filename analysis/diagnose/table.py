"""The per-effect table on the generator's own cases (for docs/diagnosis.md).

``python -m jitterloop.analysis.diagnose.table [SEEDS]`` prints a Markdown table: per
effect, the share named correctly, the median relative error of the main
parameter (named cases only), the median held-out fit before and after.
"""

from __future__ import annotations

import sys

import numpy as np

from jitterloop.plant.effects import effect_class

from jitterloop.analysis.diagnose.cases import CASE_EFFECTS, PLANTS, generate_case
from jitterloop.analysis.diagnose.core import diagnose

__all__ = ["case_rows", "effect_table"]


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


if __name__ == "__main__":  # pragma: no cover - a documentation script
    seeds = range(int(sys.argv[1])) if len(sys.argv) > 1 else (0,)
    rows = case_rows(seeds)
    for r in rows:
        print(r)
    print(effect_table(rows))
