"""The case generator's compositions ``a+b`` (issue 11 item 9) and its single cases of every effect."""

import json

import numpy as np
import pytest

from jitterloop.plant.effects import make_effect, simulate, simulate_sampled

from jitterloop.analysis.diagnose.cases import (
    GENERATED_EFFECTS,
    PAIRS,
    PLANT_SIDE,
    check_case_effect,
    generate_case,
    side,
)
from jitterloop.analysis.diagnose.effects import REGISTRY
from jitterloop.services.cli.main import main


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def _spread(case):
    # the output spread the sizes are drawn against: the nominal plant's free run from the recorded input
    return float(np.std(simulate_sampled(case.model.plant, case.data.h, case.data.u)))


def test_every_registered_effect_has_a_generator():
    # absolute_output (a sign-blind sensor, for the coupled drives' record) has no generated case yet
    assert set(REGISTRY) <= set(GENERATED_EFFECTS)
    assert set(PLANT_SIDE) == {n for n in REGISTRY if side(n) == "plant"}


@pytest.mark.parametrize("pair", ["gain_mismatch+sensor_offset", "dead_zone+input_offset"])
def test_open_loop_pair_is_both_effects_on_the_fast_route(pair):
    # independent route: the lfilter simulation of the recorded input through both effects, then the noise
    case = generate_case(pair, "motor", "open", 3)
    a, b = pair.split("+")
    assert [n for n, _ in case.members] == [a, b]
    assert case.parameters == {n: q for n, q in case.members}
    p, h, u = case.model.plant, case.data.h, case.data.u
    both = [make_effect(n, **q) for n, q in case.members]
    y_clean = simulate_sampled(p, h, u, both)
    noise = case.data.y - y_clean  # both output effects here are additive: the noise passes unchanged
    # what is left is the measurement noise, of the recorded size
    assert _rms(noise - noise.mean()) == pytest.approx(case.noise_std, rel=0.15)
    y_nom = simulate_sampled(p, h, u)
    # the noise is sized to the pair's contribution together
    assert 0.6 <= case.noise_std / _rms(y_clean - y_nom) <= 1.4
    # each member alone contributes what the truth says, 3-10 % of the output's spread (or less at full size)
    sy = _spread(case)
    for (n, q), c in zip(case.members, case.contributions):
        alone = _rms(simulate_sampled(p, h, u, [make_effect(n, **q)]) - y_nom)
        assert alone == pytest.approx(c, rel=1e-6)
        assert alone <= 0.10 * sy * 1.02


def test_force_pair_is_both_effects_on_the_event_route():
    case = generate_case("coulomb_friction+input_offset", "motor", "open", 0)
    p, h, u = case.model.plant, case.data.h, case.data.u
    both = [make_effect(n, **q) for n, q in case.members]
    y_clean = simulate(p, h, u, both).y
    r = case.data.y - y_clean
    assert _rms(r) == pytest.approx(case.noise_std, rel=0.15)
    # the sizes: each member's contribution alone from the event-driven simulation
    sy = _spread(case)
    y_nom = simulate_sampled(p, h, u)
    for (n, q), c in zip(case.members, case.contributions):
        alone = _rms(simulate(p, h, u, [make_effect(n, **q)]).y - y_nom)
        assert alone == pytest.approx(c, rel=1e-6)
        assert 0.03 * sy * 0.98 <= alone <= 0.10 * sy * 1.02


def test_a_pair_is_deterministic_and_not_its_single_member():
    a = generate_case("state_nonlinearity+dead_time", "second", "closed", 1)
    b = generate_case("state_nonlinearity+dead_time", "second", "closed", 1)
    assert np.array_equal(a.data.y, b.data.y) and a.parameters == b.parameters
    single = generate_case("state_nonlinearity", "second", "closed", 1)
    assert not np.array_equal(a.data.y, single.data.y)
    assert a.name == "state_nonlinearity+dead_time-second-closed-s1"


def test_pairs_are_a_force_with_an_input_side_effect_or_a_sensor_offset():
    assert len(PAIRS) == len(set(PAIRS)) == 30
    for pair in PAIRS:
        a, b = pair.split("+")
        check_case_effect(pair)
        assert side(a) == "plant" and (side(b) == "input" or b == "sensor_offset")


@pytest.mark.parametrize("bad, words", [
    ("coulomb_friction+asymmetric_friction", "two force effects"),
    ("dead_zone+dead_zone", "same effect twice"),
    ("dead_zone+stiction", "unknown effect(s) 'stiction'"),
    ("none+dead_zone", "unknown effect(s) 'none'"),
    ("dead_zone+backlash+saturation", "expected two effects"),
    ("stiction", "unknown effect 'stiction'"),
])
def test_impossible_names_are_one_clear_error(bad, words):
    with pytest.raises(ValueError) as exc:
        generate_case(bad, "motor", "open", 0)
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_make_cases_writes_a_pair(tmp_path, capsys):
    out = tmp_path / "c"
    rc = main(["make-cases", str(out), "--effects", "coulomb_friction+gain_mismatch,none", "--plants", "motor",
               "--loop", "closed", "--quiet"])
    assert rc == 0
    truth = json.loads((out / "coulomb_friction+gain_mismatch-motor-closed-s0" / "truth.json").read_text())
    assert truth["effect"] == "coulomb_friction+gain_mismatch"
    assert [e["effect"] for e in truth["effects"]] == ["coulomb_friction", "gain_mismatch"]
    case = generate_case("coulomb_friction+gain_mismatch", "motor", "closed", 0)
    assert truth["parameters"] == case.parameters
    assert [e["parameters"] for e in truth["effects"]] == [q for _, q in case.members]
    assert json.loads((out / "none-motor-closed-s0" / "truth.json").read_text())["effects"] == []
    capsys.readouterr()
    assert main(["make-cases", str(tmp_path / "d"), "--effects", "coulomb_friction+state_nonlinearity"]) == 2
    err = capsys.readouterr().err
    assert "two force effects" in err and not (tmp_path / "d").exists()
