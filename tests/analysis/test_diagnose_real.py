"""The measured data sets: shipped with the repository, their nominal models, and what the tool says.

Every data set is diagnosed against its nominal model (once per session,
:func:`_diagnosis`), from a fresh clone: the records live in the package.
Each test asserts what the tool answers and that the answer is the physics
the data's authors document, or that the tool says honestly what remains
unexplained (:func:`jitterloop.analysis.diagnose.real.verdict`). The robot
arm is the negative control (no false alarm); so is the dryer against its
full model (the dead time included), while the same model without its
delay must give the dead time back.
"""

import gzip
import re
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from jitterloop.analysis.diagnose import diagnose, fit_percent
from jitterloop.analysis.diagnose.data import DataError, load_csv
from jitterloop.analysis.diagnose.real import REAL_DATASETS, REAL_ROOT, real_table, verdict
from jitterloop.analysis.diagnose.simulation import Segment, predict

REPO = Path(__file__).resolve().parents[2]


@lru_cache(maxsize=None)
def _diagnosis(name):
    r = REAL_DATASETS[name]
    return diagnose(r.load(), r.model())


def test_real_data_ship_with_the_repository_and_their_readmes():
    assert REAL_ROOT.is_dir() and "shared" not in REAL_ROOT.parts
    for r in REAL_DATASETS.values():
        for rel in {r.est, r.val} | ({r.model_file} if r.model_file else set()):
            assert (REAL_ROOT / rel).is_file(), rel
            readme = ((REAL_ROOT / rel).parent / "README.md").read_text()
            assert "**Source**" in readme and re.search(r"\*\*Licen[cs]e", readme), rel
    index = (REAL_ROOT / "README.md").read_text()
    for folder in {Path(r.val).parts[0] for r in REAL_DATASETS.values()}:
        assert f"`{folder}`" in index, folder


def test_no_code_reads_the_shared_data_folder():
    outside = "/".join(("shared", "data"))  # spelled so that this file does not match itself
    hits = [str(p.relative_to(REPO)) for p in REPO.rglob("*.py")
            if ".git" not in p.parts and outside in p.read_text(errors="replace")]
    assert hits == []


def test_every_real_dataset_has_a_documented_nominal_model():
    assert set(REAL_DATASETS) == {"cascaded_tanks", "buck_converter", "robot_arm", "ball_beam", "dryer",
                                  "dryer_with_delay", "coupled_drives", "wiener_hammerstein", "f16_gvt"}
    for r in REAL_DATASETS.values():
        m = r.model()
        assert "fit" in r.note and r.physics and r.reference
        if not r.model_file:
            assert m.plant.order == 2 * r.pairs + int(r.real_pole)


def test_gzip_records_load_and_a_bad_one_says_so(tmp_path):
    d = load_csv(REAL_ROOT / "wiener_hammerstein" / "wh_test.csv.gz")
    assert len(d) == 88000 and d.h == pytest.approx(1 / 51200)
    raw = gzip.compress(b"t,u,y\n0,1,2\n1,1,2\n2,1,2\n")
    (tmp_path / "ok.csv.gz").write_bytes(raw)
    assert load_csv(tmp_path / "ok.csv.gz").y.tolist() == [2.0, 2.0, 2.0]
    (tmp_path / "plain.csv.gz").write_text("t,u,y\n0,1,2\n")
    with pytest.raises(DataError, match="plain.csv.gz: expected a gzip-compressed CSV"):
        load_csv(tmp_path / "plain.csv.gz")
    (tmp_path / "cut.csv.gz").write_bytes(gzip.compress(b"t,u,y\n" + b"0,1,2\n" * 2000)[:60])
    with pytest.raises(DataError, match="cut.csv.gz: expected a complete gzip-compressed CSV"):
        load_csv(tmp_path / "cut.csv.gz")


def test_f16_nominal_model_matches_the_measured_frf_and_the_level_1_record():
    r = REAL_DATASETS["f16_gvt"]
    frf = np.loadtxt(REAL_ROOT / r.est, delimiter=",", skiprows=1)
    _, g = signal.freqs(r.num, r.den, worN=2 * np.pi * frf[:, 0])  # scipy's route, not the fit's own
    G = frf[:, 1] + 1j * frf[:, 2]
    assert np.linalg.norm(g - G) / np.linalg.norm(G) < 0.2
    d1 = load_csv(REAL_ROOT / "f16_gvt" / "f16_level1_tuy.csv.gz").segment(8192, 16384)
    assert fit_percent(d1.y, predict(Segment(r.model().plant, d1.h, d1.u, d1.y))) > 75.0
    d7 = r.load()  # level 7: the linear model from level 1 fails there
    assert fit_percent(d7.y, predict(Segment(r.model().plant, d7.h, d7.u, d7.y))) < 0.0


def test_dryer_model_file_is_in_deviation_variables():
    r = REAL_DATASETS["dryer_with_delay"]
    u0, y0 = r.operating_point()
    assert (u0, y0) == pytest.approx((4.994, 4.84337228))
    d = r.load()
    second = d.segment(500, 1000)
    assert fit_percent(second.y, predict(Segment(r.model().plant, d.h, second.u, second.y, 0.16))) > 80.0


def test_robot_arm_no_false_alarm():
    r = REAL_DATASETS["robot_arm"]
    data = r.load()
    n = len(data)
    second = data.segment(n // 2, n)  # the model was fitted on the first half
    assert fit_percent(second.y, predict(Segment(r.model().plant, data.h, second.u, second.y))) > 85.0
    d = _diagnosis("robot_arm")
    assert not d.mismatch and d.effect == "none"
