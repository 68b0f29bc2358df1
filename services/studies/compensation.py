"""Delay compensation against the paper's models: the deadline buffer of Luck and Ray (1990).

Luck and Ray, "An observer-based compensator for distributed delays",
*Automatica* 26(5), 1990: a buffer at the actuator applies every command at a
fixed deadline after its sample, so the random sampling-to-actuation delay
becomes a constant one, which a time-invariant design handles. Here the
deadline is the delay profile's upper bound (``Scenario.compensation =
"buffer"``) and the controller is the paper's adaptive model 2, whose
fractional dead-time term now identifies a constant delay exactly.

:func:`compare` runs the paper's eight cells (2 plants x 4 delay sequences)
over seeds with model 1, model 2 and buffer + model 2 in process and returns
the sampled ISE median [min, max] and the divergences per cell; ``python -m
jitterloop.services.studies.compensation`` prints the README's table.
"""

from __future__ import annotations

import math
import statistics
import sys

from jitterloop.analysis.metrics import run_metrics
from jitterloop.plant.delays import PAPER_DELAYS

from jitterloop.services.loop.scenario import Scenario
from jitterloop.services.studies.experiment import run_inproc

__all__ = ["VARIANTS", "compare", "format_table"]

#: Column -> Scenario fields.
VARIANTS = {"model 1": {"model": 1}, "model 2": {"model": 2}, "buffer + model 2": {"model": 2, "compensation": "buffer"}}


def compare(seeds=range(20), plants=("first", "second"), delays=PAPER_DELAYS) -> dict:
    """``{(plant, delay, variant): {"ise": [...], "diverged": n}}`` over the seeds."""
    out = {}
    for plant in plants:
        for delay in delays:
            for name, kw in VARIANTS.items():
                ises, div = [], 0
                for seed in seeds:
                    sc = Scenario(plant, delay, seed=seed, **kw)
                    m = run_metrics(run_inproc(sc), sc.preset)
                    div += bool(m.diverged)
                    ises.append(math.inf if m.diverged else float(m.ise))
                out[(plant, delay, name)] = {"ise": ises, "diverged": div}
    return out


def _cell(r) -> str:
    fin = [x for x in r["ise"] if math.isfinite(x)]
    if not fin:
        return f"div. in {r['diverged']}/{len(r['ise'])}"
    s = f"{statistics.median(r['ise']):.1f} [{min(fin):.1f}, {max(fin):.1f}]"
    return s + (f", div. {r['diverged']}/{len(r['ise'])}" if r["diverged"] else "")


def format_table(res: dict) -> str:
    """Markdown: one table a plant, a row a delay sequence, a column a variant."""
    plants = list(dict.fromkeys(k[0] for k in res))
    delays = list(dict.fromkeys(k[1] for k in res))
    lines = []
    for plant in plants:
        lines += [f"| {plant} order | " + " | ".join(VARIANTS) + " |", "| --- |" + " --- |" * len(VARIANTS)]
        for d in delays:
            lines.append(f"| {d} | " + " | ".join(_cell(res[(plant, d, v)]) for v in VARIANTS) + " |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover - the README's table
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    print(format_table(compare(range(n))))
