"""``reproduce`` end to end: distributed by default, every run recorded, same numbers in process."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from jitterloop.analysis.recording import read_recording
from jitterloop.services.studies.reproduce import reproduce

CHANNELS = {"sample", "control", "applied", "bus", "plant_init"}


@pytest.fixture(scope="module")
def zenoh_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("zenoh") / "out"
    return out, reproduce(1, out, progress=False, transport="zenoh")


def test_report_names_every_runs_recording_relative_to_itself(zenoh_run):
    out, report = zenoh_run
    on_disk = json.loads((out / "report.json").read_text())
    assert len(on_disk["runs"]) == 16
    for row in on_disk["runs"]:
        mcap = out / row["recording"]
        assert mcap.is_file() and mcap.with_suffix(".rrd").is_file()
        rec = read_recording(mcap)
        assert not rec.warnings and not rec.truncated
        assert CHANNELS <= {c.ch for c in rec.channels}
        assert rec.metadata["plant"] == row["plant"] and rec.metadata["seed"] == row["seed"]


def _rerun_cli():
    exe = shutil.which("rerun", path=os.path.dirname(sys.executable)) or shutil.which("rerun")
    if exe is None:
        pytest.skip("the rerun CLI is not installed next to this Python")
    return exe


def test_rerun_rrd_verify_passes_on_every_rrd(zenoh_run):
    out, _ = zenoh_run
    rrds = sorted((out / "recordings").glob("*.rrd"))
    assert len(rrds) == 16
    exe = _rerun_cli()
    r = subprocess.run([exe, "rrd", "verify", *map(str, rrds)], capture_output=True, text=True,
                       env={**os.environ, "CI": "1"}, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]


def test_distributed_and_in_process_give_the_same_rows(zenoh_run, tmp_path):
    _, report = zenoh_run
    ref = reproduce(1, tmp_path / "inproc", progress=False, transport="inproc", record=False)
    strip = lambda r: {k: v for k, v in r.items() if k != "recording"}  # noqa: E731
    assert [strip(r) for r in report["runs"]] == [strip(r) for r in ref["runs"]]


def test_an_existing_output_folder_is_refused(tmp_path):
    (tmp_path / "keep.txt").write_text("precious")
    r = subprocess.run([sys.executable, "-m", "jitterloop.services.cli", "reproduce", "--seeds", "1", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "not empty" in r.stderr
    assert (tmp_path / "keep.txt").read_text() == "precious"


def test_analyze_gives_report_json_numbers_for_each_recording(zenoh_run):
    out, _ = zenoh_run
    rows = json.loads((out / "report.json").read_text())["runs"]
    for row in (rows[2], rows[7], rows[13]):  # rd75 / gam first order, rd100 second order
        r = subprocess.run([sys.executable, "-m", "jitterloop.services.cli", "analyze", str(out / row["recording"]), "--json"],
                           capture_output=True, text=True, timeout=120, env={**os.environ, "CI": "1"})
        assert r.returncode == 0, r.stderr
        got = json.loads(r.stdout)
        assert got["ise"] == row["ise"] and got["ise_continuous"] == row["ise_continuous"]
        assert got["params"] == row["params"]
        assert set(got["convergence"]) == set(row["params"])


def test_the_quickstart_form_runs_with_its_default_relative_output_folder(tmp_path):
    """`jitterloop reproduce` from a fresh folder: default runs/reproduce-*, relative paths everywhere."""
    root = Path(__file__).resolve().parents[3]
    env = {**os.environ, "CI": "1", "PYTHONPATH": str(root)}
    r = subprocess.run([sys.executable, "-m", "jitterloop.services.cli", "reproduce", "--seeds", "1", "--quiet", "--no-report"],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    (run_dir,) = (tmp_path / "runs").iterdir()
    rows = json.loads((run_dir / "report.json").read_text())["runs"]
    assert len(rows) == 16 and all((run_dir / row["recording"]).is_file() for row in rows)


def test_in_process_rows_are_the_same_on_ray(tmp_path):
    local = reproduce(1, tmp_path / "local", jobs=1, progress=False, transport="inproc", record=False)
    ray = reproduce(1, tmp_path / "ray", jobs=2, progress=False, transport="inproc", record=False, engine="ray")
    assert ray["runs"] == local["runs"]
    assert (tmp_path / "ray" / "report.json").read_bytes() == (tmp_path / "local" / "report.json").read_bytes()
    with pytest.raises(ValueError, match="only with --transport inproc"):
        reproduce(1, tmp_path / "z", transport="zenoh", engine="ray")


def test_the_batch_path_prints_the_same_tables(tmp_path):
    node = reproduce(2, tmp_path / "node", jobs=1, progress=False, transport="inproc", record=False)
    batch = reproduce(2, tmp_path / "batch", jobs=1, progress=False, transport="inproc", record=False, path="batch")
    assert batch["summary_text"] == node["summary_text"]
    for a, b in zip(batch["runs"], node["runs"]):
        assert a["diverged"] == b["diverged"] and a["singular_designs"] == b["singular_designs"]
        if not b["diverged"]:
            assert a["ise"] == pytest.approx(b["ise"], rel=1e-9)
    with pytest.raises(ValueError, match="--no-record"):
        reproduce(1, tmp_path / "rec", transport="inproc", record=True, path="batch")


def test_the_command_line_takes_the_batch_path_when_nothing_is_recorded(tmp_path):
    """``--no-record`` in process defaults to the batch path; recorded runs keep the node path."""
    import json

    from jitterloop.services.cli import main

    assert main(["reproduce", "--seeds", "1", "--transport", "inproc", "--no-record", "--quiet", "--no-report",
                 "--jobs", "1", "--out", str(tmp_path / "a")]) == 0
    assert json.loads((tmp_path / "a" / "report.json").read_text())["config"]["path"] == "batch"
    assert main(["reproduce", "--seeds", "1", "--transport", "inproc", "--no-record", "--path", "node", "--quiet",
                 "--no-report", "--jobs", "1", "--out", str(tmp_path / "b")]) == 0
    assert "path" not in json.loads((tmp_path / "b" / "report.json").read_text())["config"]
    assert main(["reproduce", "--seeds", "1", "--transport", "inproc", "--path", "batch", "--out",
                 str(tmp_path / "c")]) == 2
