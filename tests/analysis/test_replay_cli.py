"""``jitterloop replay``: the fit of a model file, as diagnose computes it, so a reported fit can be checked."""

import json
import re

import numpy as np
import pytest
from scipy.signal import cont2discrete, dlsim, tf2ss

from jitterloop.analysis.diagnose import fit_percent, load_data
from jitterloop.analysis.diagnose.cases import generate_case, write_case
from jitterloop.services.cli import main


def _printed(out: str, label: str) -> float:
    line = next(ln for ln in out.splitlines() if ln.startswith(label))
    return float(re.search(r": ([-0-9.e+]+) %", line).group(1))


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A generated dead-zone case, its diagnosis (four candidates, for time) and the model it exported."""
    tmp = tmp_path_factory.mktemp("replay")
    d = write_case(generate_case("dead_zone", "motor", "open", 0), tmp)
    out, toml = tmp / "d.json", tmp / "aug.toml"
    assert main(["diagnose", str(d / "data.csv"), "--model", str(d / "model.toml"), "--json", str(out),
                 "--export-model", str(toml), "--quiet",
                 "--candidates", "dead_zone,saturation,gain_mismatch,sensor_offset"]) == 0
    return d, json.loads(out.read_text()), toml


def test_replaying_the_exported_model_prints_diagnose_s_fit_after(exported, tmp_path, capsys):
    d, doc, toml = exported
    assert doc["effect"] == "dead_zone"
    capsys.readouterr()
    js = tmp_path / "r.json"
    assert main(["replay", str(d / "data.csv"), "--model", str(toml), "--json", str(js)]) == 0
    printed = _printed(capsys.readouterr().out, "held-out fit")
    r = json.loads(js.read_text())
    assert abs(r["fit_held_out"] - doc["fit_after"]) < 1e-9
    assert abs(printed - doc["fit_after"]) < 1e-9
    # with its parameters fitted on all judged blocks the file does at least as well there as held out
    assert r["fit_blocks"] >= r["fit_held_out"] - 0.5


def test_file_parameters_on_the_blocks_are_diagnose_s_fit_before_with_that_file(exported, tmp_path):
    """Diagnosing the data against the exported model reports, as fit_before, replay's fit_blocks."""
    d, _, toml = exported
    js, again = tmp_path / "r.json", tmp_path / "again.json"
    assert main(["replay", str(d / "data.csv"), "--model", str(toml), "--json", str(js)]) == 0
    assert main(["diagnose", str(d / "data.csv"), "--model", str(toml), "--json", str(again), "--quiet",
                 "--candidates", "gain_mismatch"]) == 0
    assert abs(json.loads(js.read_text())["fit_blocks"] - json.loads(again.read_text())["fit_before"]) < 1e-9


def test_a_nominal_file_replays_diagnose_s_fit_before_and_the_whole_record_by_scipy(exported, tmp_path):
    d, doc, _ = exported
    js = tmp_path / "r.json"
    assert main(["replay", str(d / "data.csv"), "--model", str(d / "model.toml"), "--json", str(js)]) == 0
    r = json.loads(js.read_text())
    assert abs(r["fit_held_out"] - doc["fit_before"]) < 1e-9
    assert abs(r["fit_blocks"] - doc["fit_before"]) < 1e-9
    # independent route for the whole record: scipy's exact ZOH discretisation, the initial state by least
    # squares on the free response (the input before the first sample held at u[0], as the diagnosis does)
    data = load_data(d / "data.csv")
    A, B, C, D, _ = cont2discrete(tf2ss([2.0], [0.5, 1.0]), data.h, method="zoh")
    u = data.u
    x_pre = np.linalg.solve(np.eye(A.shape[0]) - A, B[:, 0] * u[0])  # at rest under u[0] before the record
    _, y_forced, _ = dlsim((A, B, C, D, data.h), u, x0=x_pre)
    free = np.array([(C @ np.linalg.matrix_power(A, k))[0] for k in range(u.size)])
    c, *_ = np.linalg.lstsq(free, data.y - y_forced[:, 0], rcond=None)
    assert abs(r["fit"] - fit_percent(data.y, y_forced[:, 0] + free @ c)) < 1e-6


def test_the_whole_record_fit_is_diagnose_replay_s(exported, tmp_path):
    d, _, toml = exported
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["replay", str(d / "data.csv"), "--model", str(toml), "--json", str(a)]) == 0
    assert main(["diagnose", str(d / "data.csv"), "--model", str(toml), "--json", str(b), "--replay", "--quiet"]) == 0
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    assert ra["fit"] == rb["fit"] and ra["fit_file_x0"] == rb["fit_file_x0"]


def test_plot_and_bad_input_one_line_exit_2(exported, tmp_path, capsys):
    d, _, toml = exported
    png = tmp_path / "p.png"
    assert main(["replay", str(d / "data.csv"), "--model", str(toml), "--plot", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    capsys.readouterr()
    for argv in (["replay", str(tmp_path / "missing.csv"), "--model", str(toml)],
                 ["replay", str(d / "data.csv"), "--model", str(tmp_path / "missing.toml")],
                 ["replay", str(d / "data.csv"), "--model", str(toml), "--plot", str(png)],
                 ["replay", str(d / "data.csv"), "--model", str(toml), "--json", str(tmp_path / "no" / "r.json")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("jitterloop replay: error:"), err
