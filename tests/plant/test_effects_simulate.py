"""Tests of plant/effects/simulate.py against independent routes.

The reference is scipy's ``solve_ivp`` (tight tolerances) integrating the
nominal state-space ODE with the effect written out by hand: the applied
input as an explicit piecewise-constant function of time (delays, losses,
clipping, play) and, for the actuator lag, an extra hand-written state
``T dv/dt = u - v``. The fast sampled route is checked against the
event-driven one.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from jitterloop.plant.effects import (
    ActuatorLag,
    Backlash,
    DeadTime,
    EffectError,
    EffectStepper,
    PacketLoss,
    Saturation,
    VariableDelay,
    simulate,
    simulate_sampled,
)
from jitterloop.plant.lti import plant_from_tf, preset

P2 = preset("second").plant
H2 = 0.33


def _ivp(plant, events_t, events_u, t_out, lag=None, x0=None):
    """Integrate dx/dt = A x + B v, v = held input (or its lag), piece by piece."""
    A, B, C = plant.A, plant.B[:, 0], plant.C[0]
    n = plant.order
    x = np.zeros(n + (lag is not None)) if x0 is None else np.asarray(x0, float)
    breaks = sorted(set(np.concatenate([events_t, t_out])))
    held = 0.0
    out = {}
    t = 0.0
    ev = list(zip(events_t, events_u))

    def f(_t, z, u):
        if lag is None:
            return A @ z + B * u
        xs, v = z[:n], z[n]
        return np.concatenate([A @ xs + B * v, [(u - v) / lag]])

    for tb in breaks:
        if tb > t:
            sol = solve_ivp(f, (t, tb), x, args=(held,), rtol=1e-11, atol=1e-13, method="DOP853")
            x = sol.y[:, -1]
            t = tb
        while ev and ev[0][0] <= t:
            held = ev.pop(0)[1]
        out[t] = C @ x[:n]
    return np.array([out[tk] for tk in t_out])


@pytest.fixture(scope="module")
def u_cmd():
    return np.random.default_rng(3).normal(size=40)


def test_dead_time_longer_than_h_and_saturation(u_cmd):
    t = H2 * np.arange(u_cmd.size)
    run = simulate(P2, H2, u_cmd, [DeadTime(2.3 * H2), Saturation(-0.6, 0.8)])
    ref = _ivp(P2, t + 2.3 * H2, np.clip(u_cmd, -0.6, 0.8), t)
    assert np.max(np.abs(run.y - ref)) < 1e-8


def test_variable_delay_given_sequence(u_cmd):
    t = H2 * np.arange(u_cmd.size)
    taus = np.random.default_rng(5).uniform(0, H2 * 0.999, size=u_cmd.size)
    run = simulate(P2, H2, u_cmd, [VariableDelay(float(taus.mean()), taus=tuple(taus))])
    ref = _ivp(P2, t + taus, u_cmd, t)
    assert np.max(np.abs(run.y - ref)) < 1e-8
    assert np.allclose(run.t_apply, t + taus)


def test_variable_delay_draws_stay_below_h_with_the_mean():
    tau = VariableDelay(0.7).sequence(20000, 1.0, np.random.default_rng(0))
    assert tau.max() < 1.0 and tau.min() >= 0.4 - 1e-12
    assert abs(tau.mean() - 0.7) < 0.01
    with pytest.raises(EffectError, match="tau_mean < h"):
        VariableDelay(1.2).sequence(3, 1.0, None)


def test_packet_loss_holds_the_last_value(u_cmd):
    t = H2 * np.arange(u_cmd.size)
    lost = PacketLoss(0.3).draw(u_cmd.size, np.random.default_rng(9))
    run = simulate(P2, H2, u_cmd, [PacketLoss(0.3)], seed=np.random.default_rng(9))
    ref = _ivp(P2, t[~lost], u_cmd[~lost], t)
    assert np.max(np.abs(run.y - ref)) < 1e-8
    fast = simulate_sampled(P2, H2, u_cmd, [PacketLoss(0.3)], lost=lost)
    assert np.max(np.abs(fast - run.y)) < 1e-10


def test_actuator_lag_is_an_extra_state(u_cmd):
    t = H2 * np.arange(u_cmd.size)
    run = simulate(P2, H2, u_cmd, [ActuatorLag(0.4)])
    ref = _ivp(P2, t, u_cmd, t, lag=0.4)
    assert np.max(np.abs(run.y - ref)) < 1e-8


def test_backlash_then_delay(u_cmd):
    t = H2 * np.arange(u_cmd.size)
    w = 0.5
    b, ref_u = 0.0, []
    b = u_cmd[0]
    for v in u_cmd:  # the play operator written out
        b = v - w / 2 if v > b + w / 2 else (v + w / 2 if v < b - w / 2 else b)
        ref_u.append(b)
    run = simulate(P2, H2, u_cmd, [Backlash(w), DeadTime(0.4 * H2)])
    ref = _ivp(P2, t + 0.4 * H2, np.array(ref_u), t)
    assert np.max(np.abs(run.y - ref)) < 1e-8


@pytest.mark.parametrize("effects", [[], [DeadTime(0.37)], [DeadTime(1.9)], [ActuatorLag(0.5), Saturation(-1, 0.5)],
                                     [Backlash(0.3), DeadTime(0.5)]])
def test_fast_route_equals_event_route(effects):
    rng = np.random.default_rng(1)
    u = rng.normal(size=120)
    p = plant_from_tf([2.0, 1.0], [1.0, 1.2, 2.0])
    from jitterloop.plant.effects import augmented_plant

    x0 = rng.normal(size=augmented_plant(p, effects).order)
    a = simulate(p, H2, u, effects, x0=x0, u_init=0.4).y
    b = simulate_sampled(p, H2, u, effects, x0=x0, u_init=0.4)
    assert np.max(np.abs(a - b)) < 1e-10


def test_stepper_closed_loop_matches_batch_on_the_same_commands():
    rng = np.random.default_rng(2)
    st = EffectStepper(P2, H2, [DeadTime(0.2), Saturation(-0.5, 0.5)])
    u = []
    for k in range(60):
        y = st.measure()
        u.append(float(1.0 - y + 0.1 * rng.normal()))
        st.command(u[-1])
    batch = simulate(P2, H2, u, [DeadTime(0.2), Saturation(-0.5, 0.5)])
    st2 = EffectStepper(P2, H2, [DeadTime(0.2), Saturation(-0.5, 0.5)])
    ys = []
    for v in u:
        ys.append(st2.measure())
        st2.command(v)
    assert np.allclose(ys, batch.y, atol=1e-14)
