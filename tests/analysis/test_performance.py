"""IAE, ITAE, overshoot, settling and effort against closed forms and against the exact ISE."""

import math

import numpy as np
import pytest

from jitterloop.analysis.ise import continuous_ise
from jitterloop.analysis.performance import (
    Performance,
    continuous_metrics,
    output_trajectory,
    performance,
    reference_steps,
    sampled_metrics,
    trajectory,
)
from jitterloop.analysis.runlog import RunLog
from jitterloop.plant.lti import plant_from_tf, preset
from jitterloop.services.loop.scenario import Scenario
from jitterloop.services.studies.experiment import run_inproc


@pytest.fixture(scope="module")
def first_preset():
    return preset("first")


@pytest.fixture(scope="module")
def first_rd75_log():
    return run_inproc(Scenario("first", "rd75", 2, 0))


def _open_loop_log(plant, h, n, u_value=1.0, tau=0.0):
    """A 'run' whose input is a unit step applied at tau and the reference a unit step at 0."""
    t = h * np.arange(n)
    y, _ = output_trajectory(plant, np.zeros(plant.order), [tau], [u_value], t)
    u = np.full(n, np.nan)
    u[0] = u_value
    t_apply = np.full(n, np.nan)
    t_apply[0] = tau
    return RunLog(h, np.arange(n), t, np.ones(n), y, np.where(np.isnan(u), u_value, u), t_apply, t_apply - t,
                  np.zeros((n, 1)), ("a1",), 0, np.zeros(plant.order))


FIRST = plant_from_tf([2.0], [1.0, 2.0])  # 2 / (s + 2): y = 1 - e^{-2t}
ZETA, WN = 0.3, 2.0
SECOND = plant_from_tf([WN**2], [1.0, 2 * ZETA * WN, WN**2])


def test_first_order_step_closed_forms():
    a, T = 2.0, 5.0
    log = _open_loop_log(FIRST, 0.5, 11)
    perf = continuous_metrics(log, FIRST, (0.0, T))
    iae = (1 - math.exp(-a * T)) / a
    itae = (1 - (1 + a * T) * math.exp(-a * T)) / a**2
    assert perf.iae == pytest.approx(iae, rel=1e-5)
    assert perf.itae == pytest.approx(itae, rel=1e-5)
    (step,) = perf.steps
    assert (step.t_step, step.r_from, step.r_to) == (0.0, 0.0, 1.0)
    assert step.overshoot == 0.0
    # e^{-a t} = 0.02  ->  t = ln(50) / a, refined by root finding
    assert step.settling_time == pytest.approx(math.log(50) / a, abs=1e-9)


def test_first_order_sampled_route_is_the_rectangle_rule():
    a, h = 2.0, 0.5
    log = _open_loop_log(FIRST, h, 11)
    s = sampled_metrics(log, (0.0, 5.0))
    k = np.arange(11)
    assert s.iae == pytest.approx(h * np.sum(np.exp(-a * h * k)), rel=1e-12)
    assert s.itae == pytest.approx(h * np.sum(h * k * np.exp(-a * h * k)), rel=1e-12)
    # first sample with e^{-a t_k} <= 0.02: t = 2.0 (e^-4 = 0.018), the one before is 1.5 (0.05)
    assert s.steps[0].settling_time == pytest.approx(2.0)


def test_second_order_overshoot_and_settling_closed_form():
    wd = WN * math.sqrt(1 - ZETA**2)
    log = _open_loop_log(SECOND, 0.25, 81)
    perf = continuous_metrics(log, SECOND, (0.0, 20.0), band=0.02, points_per_period=400)
    (step,) = perf.steps
    assert step.overshoot == pytest.approx(math.exp(-ZETA * math.pi / math.sqrt(1 - ZETA**2)), rel=1e-5)
    # settling: the last instant where |e(t)| = 0.02, e(t) = e^{-z wn t} cos(wd t - phi) / sqrt(1 - z^2)
    phi = math.atan2(ZETA, math.sqrt(1 - ZETA**2))
    e = lambda t: math.exp(-ZETA * WN * t) * math.cos(wd * t - phi) / math.sqrt(1 - ZETA**2)
    ts = step.settling_time
    assert abs(abs(e(ts)) - 0.02) < 1e-9
    grid = np.linspace(ts + 1e-6, 20.0, 20001)
    assert max(abs(e(t)) for t in grid) <= 0.02
    # IAE by an independent quadrature of the closed form (fine midpoint rule)
    tt = np.linspace(0, 20, 400001)
    mid = 0.5 * (tt[1:] + tt[:-1])
    ee = np.abs(np.exp(-ZETA * WN * mid) * np.cos(wd * mid - phi) / math.sqrt(1 - ZETA**2))
    assert perf.iae == pytest.approx(float(np.sum(ee) * (tt[1] - tt[0])), rel=1e-5)


def test_trajectory_matches_the_exact_continuous_ise(first_rd75_log, first_preset):
    log, p = first_rd75_log, first_preset
    tr = trajectory(log, p.plant, p.ise_window, 200)
    e2 = tr.e**2
    grid_ise = float(np.sum(0.5 * (e2[1:] + e2[:-1]) * np.diff(tr.t)))
    t_apply, u_apply = log.applied_inputs()
    exact = continuous_ise(p.plant, log.x0, t_apply, u_apply, log.t, log.r, p.ise_window)
    assert grid_ise == pytest.approx(exact, rel=1e-5)
    # the trajectory passes through the samples
    y_at = np.interp(log.t[(log.t > p.ise_window[0]) & (log.t < p.ise_window[1])], tr.t, tr.y)
    inside = (log.t > p.ise_window[0]) & (log.t < p.ise_window[1])
    assert np.allclose(y_at, log.y[inside], atol=1e-9)


def test_reference_steps_and_effort_on_a_run(first_rd75_log, first_preset):
    log, p = first_rd75_log, first_preset
    perf = performance(log, p)
    assert isinstance(perf, Performance)
    window, band, sampled, cont = perf  # unpacks like a tuple
    assert window == p.ise_window and band == 0.02
    assert [(k, a, b) for k, a, b in reference_steps(log.t, log.r)] == [(0, 0.0, 1.0), (30, 1.0, -1.0), (60, -1.0, 1.0)]
    assert [s.t_step for s in sampled.steps] == pytest.approx([84.0, 168.0])
    # sampled effort by hand
    m = (log.t >= 70 - 1e-9) & (log.t <= 224 + 1e-9)
    du = np.diff(np.concatenate([[0.0], log.u]))
    assert sampled.effort.energy == pytest.approx(log.h * np.sum(log.u[m] ** 2))
    assert sampled.effort.total_variation == pytest.approx(np.sum(np.abs(du[m])))
    # continuous energy by hand: the applied staircase clipped to the window
    ta, ua = log.applied_inputs()
    edges = np.clip(np.append(ta, 224.0), 70.0, 224.0)
    assert cont.effort.energy == pytest.approx(float(np.sum(np.diff(edges) * ua**2)), rel=1e-12)
    # IAE of the segments add up to at most the window's IAE
    assert sum(s.iae for s in cont.steps) <= cont.iae + 1e-12
    assert cont.iae == pytest.approx(sum(s.iae for s in cont.steps) + _iae_before(log, p, 84.0), rel=1e-6)


def _iae_before(log, p, t1):
    return continuous_metrics(log, p.plant, (p.ise_window[0], t1)).iae


def test_window_is_configurable(first_rd75_log, first_preset):
    full = performance(first_rd75_log, first_preset, window=(0.0, 229.6))
    assert len(full.sampled.steps) == 3
    assert full.sampled.iae > performance(first_rd75_log, first_preset).sampled.iae


def test_the_vectorised_continuous_ise_equals_the_segment_by_segment_one(first_rd75_log, first_preset):
    from jitterloop.analysis.ise import continuous_ise_segments

    log, p = first_rd75_log, first_preset
    t_apply, u_apply = log.applied_inputs()
    for window in (p.ise_window, (0.0, 230.0), (71.3, 71.9)):
        exact = continuous_ise(p.plant, log.x0, t_apply, u_apply, log.t, log.r, window)
        assert continuous_ise_segments(p.plant, log.x0, t_apply, u_apply, log.t, log.r, window) == pytest.approx(exact, rel=1e-12)
    second = preset("second")
    rng = np.random.default_rng(3)
    t_u = np.sort(rng.uniform(0, 20, 40))
    u = rng.normal(size=40)
    t_r = np.arange(0, 20, 0.33)
    r = np.sign(np.sin(t_r))
    exact = continuous_ise(second.plant, [0.2, -0.1], t_u, u, t_r, r, (3.0, 17.0))
    assert continuous_ise_segments(second.plant, [0.2, -0.1], t_u, u, t_r, r, (3.0, 17.0)) == pytest.approx(exact, rel=1e-12)
