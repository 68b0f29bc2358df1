"""Sweeps: grid, rule of thumb, determinism across worker counts, the same numbers as a plain run."""

import json
import math

import numpy as np
import pytest
from matplotlib.image import imread

from jitterloop.analysis.metrics import run_metrics
from jitterloop.analysis.sweep import (
    DEFAULT_BOUNDS,
    SweepPoint,
    experiment_for,
    format_sweep,
    plot_sweep,
    rule_of_thumb_periods,
    run_sweep,
    summarize_sweep,
    sweep_points,
    window_for,
    write_sweep_json,
)
from jitterloop.plant.lti import preset
from jitterloop.services.cli import main
from jitterloop.services.cli.sweep import parse_bounds
from jitterloop.services.studies.sweep import run_point
from jitterloop.services.loop.scenario import Scenario
from jitterloop.services.studies.experiment import run_inproc


def test_rule_of_thumb_contains_the_papers_periods_as_upper_limits():
    first = rule_of_thumb_periods("first", 7)
    second = rule_of_thumb_periods("second", 7)
    assert first[0] == pytest.approx(11 / 10) and first[-1] == pytest.approx(11 / 4)  # N_r = 10 .. 4
    assert second[0] * 1.8 == pytest.approx(0.2) and second[-1] * 1.8 == pytest.approx(0.6)
    assert abs(first[-1] - preset("first").h) < 0.06 and abs(second[-1] - preset("second").h) < 0.005
    plant_basis = rule_of_thumb_periods("first", 2, "plant")
    assert plant_basis == pytest.approx((44 / 10, 44 / 4))
    assert rule_of_thumb_periods("second", 2, "plant") == pytest.approx((0.2 / math.sqrt(1.5), 0.6 / math.sqrt(1.5)))


def test_grid_counts():
    pts = sweep_points(seeds=range(20), n_periods=0)
    assert len(pts) == 11 * 2 * 2 * 20 and len(DEFAULT_BOUNDS) == 11
    assert {p.delay_bound for p in pts} == set(DEFAULT_BOUNDS)
    pts = sweep_points(plants=("second",), models=(2,), seeds=range(2), bounds=(0.5,), n_periods=3)
    assert len(pts) == 2 * (1 + 3)


def test_experiment_stays_in_seconds():
    for plant in ("first", "second"):
        h0 = preset(plant).h
        assert experiment_for(plant, h0) == (83, 30) and window_for(plant, h0) == preset(plant).ise_window
        for h in rule_of_thumb_periods(plant, 7):
            n, half = experiment_for(plant, h)
            lo, hi = window_for(plant, h)
            assert abs(half * h - 30 * h0) <= h / 2 + 1e-12  # steps at the paper's instants, nearest sample
            assert hi <= (n - 1) * h  # the window is covered
            assert lo / (half * h) == pytest.approx(preset(plant).ise_window[0] / (30 * h0))


def test_runner_at_the_papers_h_is_the_scenario():
    """At b = 0.75 and the paper's h, the uniform sweep point is rd75 (same draws) and the same ISE."""
    p = SweepPoint("first", 2, 0.75, 2.8, 3)
    a = run_point(p)
    b = run_inproc(Scenario("first", "rd75", 2, 3))
    assert np.array_equal(a.y, b.y) and np.array_equal(a.tau, b.tau)


def test_parallel_equals_serial_and_tables(tmp_path):
    pts = sweep_points(plants=("second",), models=(1, 2), seeds=range(2), bounds=(1.0,), n_periods=1)
    serial = run_sweep(pts, run_point, jobs=1)
    parallel = run_sweep(pts, run_point, jobs=2)
    assert [r.ise for r in serial] == [r.ise for r in parallel]  # bit-identical, in point order
    assert [r.point for r in serial] == pts
    # each result is the plain metrics of its run
    r0 = serial[0]
    m = run_metrics(run_point(r0.point), preset(r0.point.plant), window=window_for(r0.point.plant, r0.point.h))
    assert r0.ise == m.ise and r0.ise_continuous == m.ise_continuous
    cells = summarize_sweep(serial)
    assert len(cells) == 2 * (1 + 1)
    c = next(c for c in cells if c.model == 2 and c.delay_bound == 1.0 and c.h == preset("second").h)
    vals = sorted(r.ise for r in serial if r.point.model == 2 and r.point.delay_bound == 1.0 and r.point.h == c.h)
    assert c.n == 2 and c.ise_median == pytest.approx(np.median(vals)) and c.ise_min == vals[0]
    text = format_sweep(cells)
    assert "100 %" in text
    svg = plot_sweep(cells, tmp_path / "s.svg")  # the shaded band is defined in the legend and the caption
    import xml.etree.ElementTree as ET

    from jitterloop.analysis.sweep import SWEEP_CAPTION

    texts = ["".join(e.itertext()).strip() for e in ET.parse(svg).getroot().iter() if e.tag.endswith("text")]
    assert "model 2: interquartile range over seeds" in texts
    assert "shaded band: interquartile range" in SWEEP_CAPTION and any("shaded band" in t for t in texts)
    assert plot_sweep(cells, tmp_path / "s.pdf").read_bytes().startswith(b"%PDF-")
    png = plot_sweep(cells, tmp_path / "s.png")
    img = imread(png)
    q = (img[..., :3].reshape(-1, 3) * 255).round().astype(np.int64)
    assert img.std() > 0.05 and np.unique(q[:, 0] << 16 | q[:, 1] << 8 | q[:, 2]).size > 20
    js = write_sweep_json(serial, cells, tmp_path / "s.json", {"x": 1})
    doc = json.loads(js.read_text())
    assert len(doc["runs"]) == len(pts) and doc["runs"][0]["ise"] == serial[0].ise


def test_parse_bounds():
    assert parse_bounds("0:1:0.1") == DEFAULT_BOUNDS
    with pytest.raises(Exception):
        parse_bounds("0:2:0.5")


def test_cli_sweep(tmp_path, capsys):
    out = tmp_path / "sw"
    rc = main(["sweep", "--plants", "first", "--models", "2", "--seeds", "1", "--bounds", "0,1",
               "--periods", "0", "--jobs", "1", "--quiet", "--out", str(out)])
    assert rc == 0
    assert (out / "sweep.json").is_file() and (out / "sweep.png").is_file()
    assert "first M2" in capsys.readouterr().out
    assert main(["sweep", "--plants", "third", "--out", str(tmp_path / "x")]) == 2
