"""The absolute-value output (a sign-blind sensor): simulation and diagnosis against independent routes."""

import numpy as np
import pytest
from scipy import signal

from jitterloop.plant.effects import AbsoluteOutput, EffectError, make_effect, simulate
from jitterloop.plant.lti import LtiPlant

from jitterloop.analysis.diagnose.effects import registered
from jitterloop.analysis.diagnose.simulation import Segment, join

PLANT = LtiPlant((4.0,), (1.0, 0.8, 4.0))  # a lightly damped pair: the output swings through zero
H = 0.05


def _prbs(n, seed):
    rng = np.random.default_rng(seed)
    return np.repeat(rng.choice([-1.0, 1.0], size=n // 10 + 1), 10)[:n]


def test_map_folds_about_the_level():
    y = np.array([-3.0, -0.5, 0.0, 0.5, 3.0])
    assert AbsoluteOutput(0.0).map_output(y).tolist() == [3.0, 0.5, 0.0, 0.5, 3.0]
    assert AbsoluteOutput(1.0).map_output(y).tolist() == [5.0, 2.5, 2.0, 1.5, 3.0]
    assert make_effect("absolute_output", level=0.5) == AbsoluteOutput(0.5)
    with pytest.raises(EffectError, match="level"):
        AbsoluteOutput(float("nan"))


def test_simulation_is_the_fold_of_scipys_zero_order_hold_response():
    u = _prbs(300, 0)
    x0 = np.array([0.3, -0.2])
    got = simulate(PLANT, H, u, [AbsoluteOutput(0.0)], x0=x0).y
    ss = signal.tf2ss(PLANT.num, PLANT.den)
    A, B, C, D, _ = signal.cont2discrete(ss, H, method="zoh")
    # scipy's controllable realisation: map the project's observable-canonical x0 through the output's
    # first samples (both realisations give the same free response)
    O_prj = np.array([(PLANT.C @ np.linalg.matrix_power(np.asarray(_phi(), float), k)).ravel() for k in range(2)])
    O_sp = np.array([(C @ np.linalg.matrix_power(A, k)).ravel() for k in range(2)])
    xs = np.linalg.solve(O_sp, O_prj @ x0)
    _, y_lin, _ = signal.dlsim((A, B, C, D, H), u, x0=xs)
    assert np.allclose(got, np.abs(y_lin.ravel()), atol=1e-9)
    assert np.any(y_lin < -0.1)  # the fold acted


def _phi():
    from jitterloop.plant.discretize import discretize
    return discretize(PLANT, H).Phi


def test_diagnosis_fits_the_fold_level_and_every_blocks_state():
    rng = np.random.default_rng(3)
    u = _prbs(600, 1)
    x0 = np.array([0.4, 0.1])
    y_lin = simulate(PLANT, H, u, x0=x0).y
    y = np.abs(y_lin) + 0.01 * rng.standard_normal(u.size)
    blocks = [Segment(PLANT, H, u[a:a + 150], y[a:a + 150], t0=a * H) for a in range(0, 600, 150)]
    seg = join(blocks)
    hooks = registered("absolute_output")
    f = hooks.fit(seg)
    assert f.parameters["level"] == pytest.approx(0.0, abs=0.02)
    yhat, _ = hooks.predict(f, seg)
    # the noise-free fold of the true linear response, block by block
    assert np.sqrt(np.mean((yhat - np.abs(y_lin)) ** 2)) < 0.01
    # the nominal linear model cannot follow the fold: the effect removes most of its misfit
    from jitterloop.analysis.diagnose.simulation import predict
    assert np.sum((y - yhat) ** 2) < 0.05 * np.sum((y - predict(seg)) ** 2)


def test_outputs_below_the_fold_rule_it_out():
    """A two-sided signal (no fold) has many samples below any fold level inside its range."""
    u = _prbs(400, 2)
    y = simulate(PLANT, H, u).y + 0.01 * np.random.default_rng(0).standard_normal(400)
    seg = join([Segment(PLANT, H, u[a:a + 100], y[a:a + 100], t0=a * H) for a in range(0, 400, 100)])
    hooks = registered("absolute_output")
    f = hooks.fit(seg)
    share = np.mean(y < f.parameters["level"] - 0.05 * np.ptp(y))
    ok, note = hooks.evidence(f, None)
    assert ok == (share <= 0.01) and (ok or "below the fold level" in note)
    folded = join([Segment(PLANT, H, s.u, np.abs(s.y)) for s in seg.pieces])
    assert hooks.evidence(hooks.fit(folded), None)[0]
