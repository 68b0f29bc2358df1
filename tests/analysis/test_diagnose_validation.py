"""Honest validation (issue 11, items 2-3): blocks over the whole record, per-candidate initial state,
and no candidate that decodes its latent inputs from the outputs it is judged on.

The unmodelled physics here is simulated by an independent route (``scipy.integrate.solve_ivp`` on a fine
grid, zero-order-hold input) or by the effect library's exact simulation; the nominal model leaves it out.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from jitterloop.plant.effects import CoulombFriction, simulate
from jitterloop.plant.lti import LtiPlant

from jitterloop.analysis.diagnose import NominalModel, dataset_from_arrays, diagnose
from jitterloop.analysis.diagnose.core import block_spans
from jitterloop.analysis.diagnose.simulation import Segment, predict_state

H = 0.05


def _steps(n, rng, hold=6):
    return np.repeat(rng.normal(0.0, 1.0, n // hold + 1), hold)[:n]


def _zoh_ivp(f, x0, u, h):
    """Sampled states of ``dx/dt = f(x, u)`` under a zero-order hold, integrated by solve_ivp."""
    x = np.asarray(x0, float)
    out = [x]
    for uk in u[:-1]:
        sol = solve_ivp(lambda t, s: f(s, uk), (0.0, h), x, rtol=1e-9, atol=1e-11, max_step=h / 8)
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def test_blocks_cover_the_record_and_thin_long_ones_from_the_start():
    assert block_spans(1200) == [(150 * i, 150 * (i + 1)) for i in range(8)]
    spans = block_spans(100_000)
    assert spans[0][0] == 0 and spans[-1][1] == 100_000
    assert sum(b - a for a, b in spans) == 12_000 and all(b - a == 1500 for a, b in spans)
    assert all(s[1] <= t[0] for s, t in zip(spans, spans[1:]))


def test_friction_initial_state_refined_on_its_own_simulation():
    """A motor released from a non-rest state with friction: the linear x0 is wrong for the hybrid model;
    the refined x0 is the true one."""
    p = LtiPlant((2.0,), (0.5, 1.0))
    rng = np.random.default_rng(0)
    u = _steps(300, rng)
    f = CoulombFriction(0.3)
    y = simulate(p, H, u, [f], x0=[1.7], u_init=u[0]).y
    seg = Segment(p, H, u, y)
    y_lin, x_lin = predict_state(seg, [f])
    y_ref, x_ref = predict_state(seg, [f], refine=True)
    assert abs(x_ref[0] - 1.7) < 1e-4 < abs(x_lin[0] - 1.7)
    assert np.max(np.abs(y_ref - y)) < 1e-4


def _extra_pole(rng, n=1200):
    u = _steps(n, rng)
    p_true = LtiPlant((2.0,), np.polymul([0.5, 1.0], [0.08, 1.0]))
    y = simulate(p_true, H, u).y
    return u, y


def _cubic_stiffness(rng, n=1200):
    """Mass-spring-damper with a hardening spring, m x'' + c x' + k x + k3 x^3 = u (solve_ivp)."""
    u = _steps(n, rng, hold=10)
    k, c, k3 = 4.0, 1.2, 3.0
    xs = _zoh_ivp(lambda s, uk: [s[1], uk - c * s[1] - k * s[0] - k3 * s[0] ** 3], [0.0, 0.0], 1.5 * u, H)
    return 1.5 * u, xs[:, 0]


def _friction(rng, n=1200):
    u = _steps(n, rng)
    return u, simulate(LtiPlant((2.0,), (0.5, 1.0)), H, u, [CoulombFriction(0.25)]).y


#: packet_loss against the true physics and the rivals that fit such data (the whole vocabulary with its
#: compositions costs minutes on the cubic case: every composition runs the Runge-Kutta flow)
_RIVALS = ("packet_loss", "variable_delay", "dead_time", "gain_mismatch", "sensor_offset", "dead_zone")


@pytest.mark.parametrize("make, nominal, truth", [
    (_extra_pole, LtiPlant((2.0,), (0.5, 1.0)), "actuator_lag"),
    (_cubic_stiffness, LtiPlant((1.0,), (1.0, 1.2, 4.0)), "state_nonlinearity"),
    (_friction, LtiPlant((2.0,), (0.5, 1.0)), "coulomb_friction"),
])
def test_packet_loss_does_not_win_on_unmodelled_physics(make, nominal, truth):
    rng = np.random.default_rng(11)
    u, y = make(rng)
    y = y + 0.01 * np.std(y) * rng.normal(size=y.size)
    d = diagnose(dataset_from_arrays(H * np.arange(u.size), u, y), NominalModel(nominal), candidates=(truth,) + _RIVALS)
    assert d.effect != "packet_loss", [(c.effect, c.score) for c in d.candidates[:3]]
    pl = [c for c in d.candidates if c.effect == "packet_loss"]
    assert not pl or pl[0].score < d.candidates[0].score
    assert len(d.x0) >= nominal.order
