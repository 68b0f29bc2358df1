"""docs/api.md: its notebook-style example runs, cell after cell, as one session."""

from __future__ import annotations

import os
import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def test_api_page_runs_as_a_notebook(tmp_path, monkeypatch, capsys):
    cells = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(cells) >= 5
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("CI", "1")  # no Rerun analytics
    namespace: dict = {}
    for i, cell in enumerate(cells):
        exec(compile(cell, f"{DOC.name} cell {i + 1}", "exec"), namespace)
    for name in ("run.mcap", "run.rrd", "run.blf", "signals.svg", "parameters.pdf"):
        assert (tmp_path / name).stat().st_size > 0, name
    out = capsys.readouterr().out
    assert "samples, h = 0.33 s" in out and "records written" in out
    assert os.path.basename(str(namespace["rec"].path)) == "run.mcap"
