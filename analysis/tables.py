"""Tables 1-5 of the paper beside ours, from a report's runs.

Ours are medians over seeds with the spread (min-max); a diverged run counts
as an infinite ISE in the median and is counted apart.
"""

from __future__ import annotations

import math

import numpy as np

from jitterloop.analysis.paper import DELAYS, PAPER_ISE, PAPER_PARAMS, PAPER_THEORY

__all__ = ["summarize", "ise_table", "params_table", "format_tables"]


def summarize(runs) -> dict:
    """Group runs by (plant, delay, model): ISE and parameter statistics."""
    groups: dict = {}
    for run in runs:
        groups.setdefault((run["plant"], run["delay"], run["model"]), []).append(run)
    out = {}
    for key, rs in groups.items():
        ise = np.array([math.inf if r["ise"] is None else r["ise"] for r in rs])
        ise_c = np.array([math.inf if r["ise_continuous"] is None else r["ise_continuous"] for r in rs])
        names = list(rs[0]["params"])
        P = np.array([[r["params"][n] for n in names] for r in rs])
        out[key] = {
            "n": len(rs),
            "diverged": int(sum(r["diverged"] for r in rs)),
            "ise_median": float(np.median(ise)),
            "ise_min": float(ise.min()),
            "ise_max": float(ise.max()),
            "ise_continuous_median": float(np.median(ise_c)),
            "params_median": dict(zip(names, np.median(P, axis=0).tolist())),
            "params_min": dict(zip(names, P.min(axis=0).tolist())),
            "params_max": dict(zip(names, P.max(axis=0).tolist())),
        }
    return out


def _num(v: float, digits: int = 1) -> str:
    if not math.isfinite(v):
        return "div."
    return f"{v:.{digits}e}" if abs(v) >= 1e4 else f"{v:.{digits}f}"


def ise_table(summary: dict, plant: str) -> list[list[str]]:
    """Rows of Table 1 (first) or 2 (second): paper vs ours, both models."""
    rows = [["S-A delay", "paper M1", "ours M1 (median [min, max])", "paper M2", "ours M2 (median [min, max])", "diverged M1/M2"]]
    for d in DELAYS:
        row = [d]
        div = []
        for m in (1, 2):
            s = summary.get((plant, d, m))
            row.append(_num(PAPER_ISE[plant][d][m - 1]))
            if s is None:
                row.append("-")
                div.append("-")
                continue
            row.append(f"{_num(s['ise_median'])} [{_num(s['ise_min'])}, {_num(s['ise_max'])}]")
            div.append(f"{s['diverged']}/{s['n']}")
        rows.append(row[:1] + [row[1], row[2], row[3], row[4], " ".join(div)])
    return rows


def params_table(summary: dict, theory: dict, plant: str, names_filter=None) -> list[list[str]]:
    """Rows of Table 3 (first) or Tables 4-5 (second): paper / ours per parameter.

    Model-2 cells add ``(E x)``, the expected value under the delay profile
    (:func:`jitterloop.analysis.theory.expected_model2_params`).
    """
    header = ["delay"]
    cols = []
    for m in (1, 2):
        names = list(PAPER_PARAMS[plant][m]["ref"])
        for n in names:
            if names_filter is None or n[0] in names_filter:
                cols.append((m, n))
                header.append(f"M{m} {n} paper/ours")
    rows = [header]
    trow = ["T (theory)"]
    for m, n in cols:
        if m == 1:
            trow.append(f"{PAPER_THEORY[plant].get(n, float('nan')):.3f}/{theory[plant]['zero_delay'][n]:.3f}")
        else:
            trow.append("---")
    rows.append(trow)
    for d in DELAYS:
        row = [d]
        for m, n in cols:
            s = summary.get((plant, d, m))
            ours = "-" if s is None else f"{s['params_median'][n]:.3f}"
            cell = f"{PAPER_PARAMS[plant][m][d][n]:.3f}/{ours}"
            if m == 2:
                cell += f" (E {theory[plant]['model2'][d][n]:.3f})"
            row.append(cell)
        rows.append(row)
    return rows


def _render(rows: list[list[str]], title: str) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"
    out = [f"**{title}**", "", line(rows[0]), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line(r) for r in rows[1:]]
    return "\n".join(out)


def format_tables(summary: dict, theory: dict) -> str:
    """Tables 1-5 as Markdown, the paper's value first in every cell."""
    parts = [
        _render(ise_table(summary, "first"), "Table 1. ISE, first-order plant (sampled, h * sum e^2)"),
        _render(ise_table(summary, "second"), "Table 2. ISE, second-order plant"),
        _render(params_table(summary, theory, "first"), "Table 3. Parameters at t = 232.4 s, first order"),
        _render(params_table(summary, theory, "second", "a"), "Table 4. Denominator at t = 27.4 s, second order"),
        _render(params_table(summary, theory, "second", "b"), "Table 5. Numerator at t = 27.4 s, second order"),
    ]
    return "\n\n".join(parts)
