"""Item 2: actuator watchdog and fail-safe; controller on missing samples."""

import numpy as np
import pytest

from jitterloop.protocol.codec import Codec
from jitterloop.services.nodes.actuator import ActuatorNode
from jitterloop.services.studies.chaos import run_chaos
from jitterloop.services.nodes.controller import ControllerNode
from jitterloop.services.loop.scenario import Scenario
from jitterloop.services.nodes.messages import BusFrame

CODEC = Codec()


def m2(k, u):
    return BusFrame(CODEC.encode_actuation("l1", u, k % 256), "controller", k, 0.0, 0.0)


def test_watchdog_off_by_default_asks_for_no_timer():
    a = ActuatorNode(codec=CODEC)
    assert a.on_message(0.0, "rx", m2(0, 1.0)).wake is None


@pytest.mark.parametrize("fail_safe, expect", [("hold", 1.0), (0.25, 0.25)])
def test_watchdog_trips_says_so_and_resumes(fail_safe, expect):
    a = ActuatorNode(codec=CODEC, watchdog=0.5, fail_safe=fail_safe)
    step = a.on_message(1.0, "rx", m2(0, 1.0))
    assert step.wake == 1.5
    trip = a.on_timer(1.5)
    assert [t["ch"] for t in trip.telemetry] == ["failsafe"]
    assert a.state.failsafe and a.state.u == expect and a.state.failsafes == 1
    assert [s.msg.u for s in trip.sends] == ([] if fail_safe == "hold" else [0.25])
    assert a.on_timer(1.6).telemetry == ()  # stays in fail-safe, says it once
    back = a.on_message(2.0, "rx", m2(1, -2.0))
    assert [t["ch"] for t in back.telemetry] == ["resume", "applied"]
    assert not a.state.failsafe and back.sends[0].msg.u == -2.0


def test_a_fresh_command_moves_the_deadline():
    a = ActuatorNode(codec=CODEC, watchdog=0.5)
    a.on_message(1.0, "rx", m2(0, 1.0))
    a.on_message(1.4, "rx", m2(1, 1.0))
    assert a.on_timer(1.5).wake == pytest.approx(1.9) and not a.state.failsafe


def test_watchdog_config_is_checked():
    for bad in (0, -1, float("nan")):
        with pytest.raises(ValueError, match="watchdog"):
            ActuatorNode(watchdog=bad)
    with pytest.raises(ValueError, match="fail_safe"):
        ActuatorNode(watchdog=1.0, fail_safe=float("inf"))


def test_controller_skips_rls_on_missing_samples_and_keeps_coefficients():
    c = ControllerNode(Scenario("first", "ref", 2).controller_config(), codec=CODEC)
    m1 = lambda k, y: BusFrame(CODEC.encode_sample("l1", y, k % 256), "sensor", k, 0.0, 0.0)  # noqa: E731
    for k in range(5):
        c.on_message(float(k), "rx", m1(k, 0.1 * k))
    theta, ctrl, updates = c.state.rls.theta.copy(), c.state.controller, c.state.rls.updates
    c.on_message(9.0, "rx", m1(9, 5.0))  # samples 5..8 lost
    s = c.state
    assert s.missing == 4 and s.rls_held == 1 and s.rls.updates == updates
    assert np.array_equal(s.rls.theta, theta) and s.controller == ctrl
    for k in range(10, 10 + s.hold):
        c.on_message(float(k), "rx", m1(k, 0.5))
    assert c.state.hold == 0 and c.state.rls.updates == updates


def test_controller_refuses_a_non_finite_estimate(monkeypatch):
    import jitterloop.services.nodes.controller as mod
    c = ControllerNode(Scenario("first", "ref", 2).controller_config(), codec=CODEC)
    good = c.state.rls
    monkeypatch.setattr(mod, "rls_update", lambda s, phi, y, lam: type(s)(s.theta * np.nan, s.P))
    step = c.on_message(0.0, "rx", BusFrame(CODEC.encode_sample("l1", 1.0, 0), "sensor", 0, 0.0, 0.0))
    assert c.state.rls is good and c.state.rls_rejected == 1
    assert np.isfinite(step.telemetry[0]["u"])


def test_loss_bursts_cost_only_the_lost_samples():
    rep = run_chaos("loss")
    assert rep.samples_lost == 8 and rep.max_dev_y < 0.05
