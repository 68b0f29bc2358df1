"""``jitterloop report RUN_DIR --scenario FILE``: the report of a user loop's recordings.

Every MCAP recording under ``RUN_DIR`` is analysed with the scenario's plant,
period and ISE window (:func:`jitterloop.analysis.recording.analyze_recording`):
one table row a recording (sampled and continuous ISE, divergence, final
parameters), one signals figure a recording, and the scenario's frozen
controller's jump-linear cost (:mod:`jitterloop.services.studies.cost`).
Writes ``RUN_DIR/report.md`` and ``RUN_DIR/figures/``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from jitterloop.analysis.figures import signals_figure
from jitterloop.analysis.recording import analyze_recording

from jitterloop.services.loop.scenario import Scenario
from jitterloop.services.loop.scenario_file import scenario_toml
from jitterloop.services.studies.cost import scenario_cost

__all__ = ["ScenarioReport", "write_scenario_report"]


@dataclass(frozen=True)
class ScenarioReport:
    """What was written: the Markdown file, the figures, how many recordings."""

    markdown: Path
    figures: tuple[Path, ...]
    n_runs: int


def write_scenario_report(run_dir, sc: Scenario) -> ScenarioReport:
    """Analyse every recording under ``run_dir`` as runs of ``sc`` and write ``report.md``."""
    run_dir = Path(run_dir)
    recs = sorted(run_dir.rglob("*.mcap"))
    if not recs:
        raise ValueError(f"{run_dir}: no .mcap recording below it")
    plant = sc.preset
    figdir = run_dir / "figures"
    figdir.mkdir(exist_ok=True)
    rows, figs = [], []
    for rec in recs:
        a = analyze_recording(rec, plant=plant)
        m = a.metrics
        params = ", ".join(f"{k} = {v:.4g}" for k, v in m.params.items())
        rows.append(f"| `{rec.name}` | {m.ise:.4g} | {m.ise_continuous:.4g} | {'yes' if m.diverged else 'no'} | {params} |")
        figs.append(signals_figure(a.log, plant.plant, figdir / f"{rec.stem}.png", title=rec.stem))
    lines = [f"# {sc.plant}: {len(recs)} recording(s)", "",
             f"Plant `{list(plant.plant.num)} / {list(plant.plant.den)}`, h = {plant.h:g} s, ISE window "
             f"{plant.ise_window[0]:g}-{plant.ise_window[1]:g} s.", "",
             "| recording | ISE (sampled) | ISE (continuous) | diverged | final parameters |",
             "| --- | --- | --- | --- | --- |", *rows, ""]
    try:
        c = scenario_cost(sc)
        lines += ["## Frozen-controller expected cost (jump-linear)", "", "```", c.summary(), "```", ""]
    except ValueError as exc:
        lines += ["## Frozen-controller expected cost (jump-linear)", "", f"not available: {exc}", ""]
    lines += ["## Figures", ""] + [f"![{f.stem}](figures/{f.name})" for f in figs]
    lines += ["", "## Scenario", "", "```toml", scenario_toml(sc).rstrip(), "```", ""]
    md = run_dir / "report.md"
    md.write_text("\n".join(lines))
    return ScenarioReport(md, tuple(figs), len(recs))
