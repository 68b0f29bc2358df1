"""Compositions (issue 11 item 1): two effects at once are named as that composition.

The data are exact simulations of the motor plant (first order, velocity
output) with two effects in one list (:func:`jitterloop.plant.effects.simulate`),
random steps at the input and white measurement noise. A single effect must
stay a single effect, clean data ``none``, and diagnosing against the
exported augmented model says ``none``.
"""

import numpy as np
import pytest

from jitterloop.plant.effects import (
    AsymmetricFriction,
    CoulombFriction,
    DeadZone,
    InputOffset,
    SensorOffset,
    make_effect,
    simulate,
    simulate_sampled,
)
from jitterloop.plant.lti import LtiPlant

from jitterloop.analysis.diagnose import DEFAULT_CANDIDATES, diagnose, load_model
from jitterloop.analysis.diagnose.candidates import fit_candidate
from jitterloop.analysis.diagnose.compose import name_of, namespaced, with_extra
from jitterloop.analysis.diagnose.data import NominalModel, dataset_from_arrays, model_toml
from jitterloop.analysis.diagnose.effects import Fitted
from jitterloop.analysis.diagnose.simulation import Segment, predict

PLANT = LtiPlant((2.0,), (0.5, 1.0))
H = 0.05


def _record(effects, seed=0, n=1200, noise=0.02):
    rng = np.random.default_rng(seed)
    change = rng.random(n) < 0.05
    change[0] = True
    u = rng.normal(size=int(change.sum()))[np.cumsum(change) - 1]
    eff = [make_effect(name, **p) for name, p in effects]
    y = simulate(PLANT, H, u, eff, u_init=float(u[0])).y + noise * rng.normal(size=n)
    return dataset_from_arrays(H * np.arange(n), u, y, None, source=f"composition seed {seed}")


def test_asymmetric_friction_is_friction_plus_input_offset():
    # why the friction + offset case leaves asymmetric_friction out: with no viscous term the two are one model
    rng = np.random.default_rng(3)
    u = np.repeat(rng.normal(size=30), 20)
    fc, c = 0.3, 0.12
    a = simulate(PLANT, H, u, [InputOffset(c), CoulombFriction(fc)], u_init=float(u[0])).y
    b = simulate(PLANT, H, u, [AsymmetricFriction(fc - c, fc + c, 0.0)], u_init=float(u[0])).y
    assert np.allclose(a, b, atol=1e-9)


def test_member_fitted_with_the_others_fixed():
    # sensor offset fitted with a dead zone part of the model (closed form) recovers the truth on clean data
    rng = np.random.default_rng(1)
    u = np.repeat(rng.normal(size=40), 15)
    y = simulate_sampled(PLANT, H, u, [DeadZone(0.3), SensorOffset(0.25)], u_init=float(u[0]))
    seg = Segment(PLANT, H, u, y)
    f = fit_candidate("sensor_offset", with_extra(seg, (DeadZone(0.3),)))
    assert f.parameters["offset"] == pytest.approx(0.25, rel=1e-6)
    assert fit_candidate("sensor_offset", seg).parameters["offset"] != pytest.approx(0.25, rel=1e-3)
    members = [Fitted("dead_zone", {"width": 0.3}, (DeadZone(0.3),), 1), f]
    assert name_of([m.effect for m in members]) == "dead_zone+sensor_offset"
    assert namespaced(members) == {"dead_zone.width": 0.3, "sensor_offset.offset": f.parameters["offset"]}


COMPOSITIONS = [
    # asymmetric friction without viscous term is this very model (test above): left out of the candidates
    ([("coulomb_friction", {"fc": 0.3}), ("input_offset", {"offset": 0.25})], ("asymmetric_friction",)),
    ([("dead_zone", {"width": 0.3}), ("sensor_offset", {"offset": 0.3})], ()),
    # a drive gain and friction: asymmetric friction's viscous term stands in for the gain, and wins alone
    ([("gain_mismatch", {"gain_ratio": 1.3}), ("coulomb_friction", {"fc": 0.3})], ()),
]


@pytest.mark.parametrize("truth, left_out", COMPOSITIONS, ids=lambda v: "+".join(e[0] for e in v) if v and
                         isinstance(v[0], tuple) else None)
def test_two_effects_are_named_as_their_composition(truth, left_out, tmp_path):
    data = _record(truth)
    model = NominalModel(PLANT)
    cands = tuple(c for c in DEFAULT_CANDIDATES if c not in left_out)
    d = diagnose(data, model, candidates=cands)
    doc = d.to_dict()
    named = {e["effect"]: e["parameters"] for e in doc["effects"]}
    assert set(named) == {name for name, _ in truth}, doc["candidates"][:3]
    for name, params in truth:
        for k, v in params.items():
            assert named[name][k] == pytest.approx(v, rel=0.2), (name, k)
    assert doc["effect"] == doc["effects"][0]["effect"] and doc["parameters"] == doc["effects"][0]["parameters"]
    top = doc["candidates"][0]
    assert set(top["effect"].split("+")) == set(named)
    assert all("." in k for k in top["parameters"])
    assert "at once" in d.explanation and all(name in d.explanation for name in named)
    # the exported augmented model: replaying it reproduces the augmented output, and it leaves nothing to find
    own = len(model.effects) + (model.input_delay > 0)
    path = tmp_path / "augmented.toml"
    path.write_text(model_toml(model, d.effects[own:], d.x0))
    m = load_model(path)
    assert {e.name for e in m.effects} == set(named)
    assert len(m.x0) == len(d.x0)
    again = diagnose(data, m, candidates=cands)
    assert again.effect == "none", [(c.effect, c.score) for c in again.candidates[:3]]
    assert again.to_dict()["effects"] == []
    assert again.fit_before == pytest.approx(d.fit_after, abs=1.0)


def test_a_single_effect_stays_single_and_clean_data_none():
    d = diagnose(_record([("coulomb_friction", {"fc": 0.3})]), NominalModel(PLANT))
    assert [e["effect"] for e in d.to_dict()["effects"]] == ["coulomb_friction"]
    assert d.parameters["fc"] == pytest.approx(0.3, rel=0.1)
    clean = diagnose(_record([], seed=2), NominalModel(PLANT))
    assert clean.effect == "none" and clean.to_dict()["effects"] == []
