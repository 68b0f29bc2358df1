"""The measured data sets: documented nominal models, and what the tool says.

The robot arm is a negative control (close to linear): no false alarm. The
other records are run to check the tool completes and reports structure it
cannot explain honestly (the findings are in docs/diagnosis.md).
"""

import pytest

from jitterloop.analysis.diagnose import diagnose, fit_percent
from jitterloop.analysis.diagnose.real import REAL_DATASETS, REAL_ROOT
from jitterloop.analysis.diagnose.simulation import Segment, predict


def test_real_data_ship_with_the_repository_and_their_readmes():
    assert REAL_ROOT.is_dir() and "shared" not in REAL_ROOT.parts
    for r in REAL_DATASETS.values():
        for rel in {r.est, r.val}:
            assert (REAL_ROOT / rel).is_file(), rel
            readme = (REAL_ROOT / rel).parent / "README.md"
            assert "Source" in readme.read_text() or "source" in readme.read_text(), readme


def test_every_real_dataset_has_a_documented_nominal_model():
    assert set(REAL_DATASETS) == {"cascaded_tanks", "buck_converter", "robot_arm", "ball_beam"}
    for r in REAL_DATASETS.values():
        assert "fit" in r.note and r.model().plant.order == 2 * r.pairs + int(r.real_pole)


def test_robot_arm_no_false_alarm():
    r = REAL_DATASETS["robot_arm"]
    data = r.load()
    n = len(data)
    second = data.segment(n // 2, n)  # the model was fitted on the first half
    m = r.model()
    assert fit_percent(second.y, predict(Segment(m.plant, data.h, second.u, second.y))) > 85.0
    d = diagnose(data, m)
    assert not d.mismatch and d.effect == "none"


@pytest.mark.parametrize("name", ["buck_converter", "ball_beam"])
def test_other_real_records_run_and_explain(name):
    r = REAL_DATASETS[name]
    d = diagnose(r.load(), r.model())
    assert d.explanation and d.effect in {"none", *[c.effect for c in d.candidates]}
    if d.effect == "none" and not (d.evidence.resid.white and d.evidence.resid.independent):
        assert "structure remains unexplained" in d.explanation
