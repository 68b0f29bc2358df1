"""The augmented model as a file (issue 11 item 7): export, read back, diagnose again."""

import numpy as np
import pytest

from jitterloop.plant.effects import DeadZone, GainMismatch

from jitterloop.analysis.diagnose import diagnose, load_model
from jitterloop.analysis.diagnose.cases import generate_case
from jitterloop.analysis.diagnose.data import DataError, NominalModel, model_toml
from jitterloop.analysis.diagnose.simulation import Segment, predict


def test_model_file_round_trip(tmp_path):
    m = NominalModel(generate_case("none", "second", "open", 0).model.plant, 0.1)
    path = tmp_path / "m.toml"
    path.write_text(model_toml(m, [DeadZone(0.2), GainMismatch(1.3)], [0.5, -0.25]))
    back = load_model(path)
    assert back.plant == m.plant and back.input_delay == 0.1
    assert back.effects == (DeadZone(0.2), GainMismatch(1.3)) and back.x0 == (0.5, -0.25)
    path.write_text(model_toml(m) + '[[effects]]\nname = "dead_zone"\nwidht = 1.0\n')
    with pytest.raises(DataError, match="unknown parameter"):
        load_model(path)


@pytest.mark.parametrize("effect, plant, loop", [("dead_zone", "motor", "open"), ("gain_mismatch", "second", "closed")])
def test_diagnosing_against_the_exported_model_says_none(effect, plant, loop, tmp_path):
    case = generate_case(effect, plant, loop, 0)
    d = diagnose(case.data, case.model)
    assert d.effect == effect
    chosen = d.effects[len(case.model.effects) + (case.model.input_delay > 0):]
    path = tmp_path / "augmented.toml"
    path.write_text(model_toml(case.model, chosen, d.x0))
    m = load_model(path)
    # replaying the file reproduces the diagnosis's augmented output
    y = predict(Segment(m.plant, case.data.h, case.data.u, case.data.y, m.input_delay, extra=m.effects))
    assert np.allclose(y, d.y_augmented, atol=1e-9 * np.ptp(case.data.y))
    again = diagnose(case.data, m)
    assert again.effect == "none", [(c.effect, c.score) for c in again.candidates[:3]]
    assert again.fit_before == pytest.approx(d.fit_after, abs=0.5)
