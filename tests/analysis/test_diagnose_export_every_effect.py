"""The augmented model is a file, for every effect (issue 11 item 7).

For a generated case of every effect of the diagnosis's registry: ``jitterloop diagnose --export-model``
writes the nominal model plus the chosen effect and ``x0``; diagnosing the same data against that file
answers ``none`` (mismatch false), and the file's fit is the first diagnosis's fit after.

The configuration per effect is one where the effect is named (docs/diagnosis.md, "Generated
compositions", gives the measured configurations and why the others are not used). To keep the run
bounded, each diagnosis tries the effect itself and every effect that is not a force (the three
force effects cost several seconds each, by their hybrid or Runge-Kutta simulation); with the force
effects in the file, a second force candidate cannot be combined with it anyway.
"""

import json

import pytest

from jitterloop.analysis.diagnose.cases import PLANT_SIDE, generate_case, write_case
from jitterloop.analysis.diagnose.effects import REGISTRY
from jitterloop.analysis.diagnose.data import load_model
from jitterloop.services.cli.main import main

#: effect -> (plant, loop, seed) of a generated case where the diagnosis names it.
CONFIGS = {
    "variable_delay": ("motor", "open", 0),
    "dead_time": ("motor", "open", 0),
    "saturation": ("motor", "closed", 0),
    "dead_zone": ("motor", "open", 0),
    "backlash": ("motor", "open", 0),
    "coulomb_friction": ("motor", "open", 0),
    "quantization": ("motor", "open", 0),
    "actuator_lag": ("motor", "open", 0),
    "gain_mismatch": ("motor", "open", 0),
    "sensor_offset": ("motor", "open", 0),
    "packet_loss": ("motor", "open", 0),
    "output_saturation": ("first", "open", 0),
    "static_output_nonlinearity": ("motor", "open", 0),
    "input_offset": ("motor", "open", 0),
    "asymmetric_friction": ("motor", "open", 0),
    "state_nonlinearity": ("motor", "open", 0),
    "absolute_output": ("second", "open", 0),
}

#: Effects that fail, with the measured reason (strict: a fix makes the test pass and then fail as XPASS).
KNOWN_FAILURES: dict[str, str] = {}

#: Effects that the data cannot tell from another, exactly: with every block's initial state fitted, a constant
#: input offset of a stable plant is its static gain times the offset plus a free response, i.e. a sensor offset
#: (the two scores are equal to the last digits; which is first is rounding).
EQUIVALENT = {"input_offset": "sensor_offset", "sensor_offset": "input_offset"}

#: The rivals every diagnosis here tries besides the effect itself.
RIVALS = tuple(n for n in REGISTRY if n not in PLANT_SIDE)


def test_every_registered_effect_is_covered():
    assert set(CONFIGS) == set(REGISTRY) - {"none"}


@pytest.mark.parametrize("effect", [
    pytest.param(e, marks=pytest.mark.xfail(reason=KNOWN_FAILURES[e], strict=True)) if e in KNOWN_FAILURES else e
    for e in CONFIGS])
def test_diagnosing_against_the_exported_model_says_none(effect, tmp_path):
    plant, loop, seed = CONFIGS[effect]
    folder = write_case(generate_case(effect, plant, loop, seed), tmp_path)
    cands = ",".join(dict.fromkeys((effect,) + RIVALS))
    first, exported, again = tmp_path / "first.json", tmp_path / "augmented.toml", tmp_path / "again.json"
    assert main(["diagnose", str(folder / "data.csv"), "--model", str(folder / "model.toml"), "--json", str(first),
                 "--candidates", cands, "--export-model", str(exported), "--quiet"]) == 0
    d = json.loads(first.read_text())
    named = d["effect"]
    assert named in (effect, EQUIVALENT.get(effect)), [(c["effect"], c["score"]) for c in d["candidates"][:3]]
    m = load_model(exported)
    # the file holds what the diagnosis simulates (a variable delay as the random delay, losses as their rate)
    assert len(m.effects) == 1 and len(m.x0) >= 1
    assert main(["diagnose", str(folder / "data.csv"), "--model", str(exported), "--json", str(again),
                 "--candidates", cands, "--quiet"]) == 0
    a = json.loads(again.read_text())
    assert a["effect"] == "none" and a["mismatch"] is False, [(c["effect"], c["score"], c["note"])
                                                              for c in a["candidates"][:3]]
    # the file explains at least what the diagnosis's cross-validated fit after said it would
    assert a["fit_before"] >= d["fit_after"] - 0.5
