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


def test_cli_exports_every_member_of_a_composition(tmp_path):
    """``--export-model`` of a composition writes all its effects and ``x0``; replaying the file reproduces it."""
    import json

    from jitterloop.plant.effects import SensorOffset, simulate_sampled
    from jitterloop.plant.lti import LtiPlant
    from jitterloop.services.cli import main

    plant = LtiPlant((2.0,), (0.5, 1.0))
    rng = np.random.default_rng(4)
    u = np.repeat(rng.normal(size=60), 20)
    y = simulate_sampled(plant, 0.05, u, [DeadZone(0.3), SensorOffset(0.3)], u_init=float(u[0]))
    y = y + 0.02 * rng.normal(size=u.size)
    csv = tmp_path / "data.csv"
    np.savetxt(csv, np.column_stack([0.05 * np.arange(u.size), u, y]), delimiter=",", header="t,u,y", comments="")
    nominal = tmp_path / "model.toml"
    nominal.write_text(model_toml(NominalModel(plant)))
    out, aug = tmp_path / "out.json", tmp_path / "aug.toml"
    assert main(["diagnose", str(csv), "--model", str(nominal), "--json", str(out), "--export-model", str(aug),
                 "--quiet", "--candidates", "dead_zone,sensor_offset,gain_mismatch"]) == 0
    doc = json.loads(out.read_text())
    assert {e["effect"] for e in doc["effects"]} == {"dead_zone", "sensor_offset"}
    m = load_model(aug)
    assert {e.name for e in m.effects} == {"dead_zone", "sensor_offset"} and len(m.x0) == len(doc["x0"])
    assert "dead_zone + sensor_offset" in aug.read_text().splitlines()[0] or "sensor_offset + dead_zone" in \
        aug.read_text().splitlines()[0]
    rep = tmp_path / "rep.json"
    assert main(["diagnose", str(csv), "--model", str(aug), "--json", str(rep), "--replay", "--quiet"]) == 0
    r = json.loads(rep.read_text())
    # the file's own x0 (first sample) replays the record with the chosen model's fit
    assert r["fit_file_x0"] == pytest.approx(r["fit"], abs=0.5) and r["fit"] > 95
