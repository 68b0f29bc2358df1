"""``jitterloop run`` never reports the ISE of a run that could not keep up (issue 15, attack 11)."""

import json

from jitterloop.services.cli.main import main


def test_a_wall_clock_too_fast_to_follow_says_so_and_withholds_the_ise(tmp_path, capsys):
    out = tmp_path / "o"
    # 5000x: a 0.56 ms sampling period, far below what processes talking over Zenoh can follow
    assert main(["run", "--clock", "wall", "--speed", "5000", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    summary = json.loads((out / "run.json").read_text())
    assert summary["complete"] is False and summary["ise"] is None and summary["ise_continuous"] is None
    assert summary["warnings"] and all(w in err for w in summary["warnings"])


def test_a_virtual_clock_run_is_complete(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", "--samples", "20", "--out", str(out)]) == 0
    summary = json.loads((out / "run.json").read_text())
    assert summary["complete"] is True and summary["samples_taken"] == 20 and summary["warnings"] == []
