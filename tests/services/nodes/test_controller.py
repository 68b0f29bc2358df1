"""Tests of services/nodes/controller.py: reference, initial estimate, and the closed loop."""

import numpy as np
import pytest

from jitterloop.plant.arx import ArxStructure, arx_model
from jitterloop.plant.discretize import discretize
from jitterloop.plant.lti import preset
from jitterloop.services.nodes.controller import initial_guess, square_wave
from jitterloop.services.loop.scenario import Scenario
from jitterloop.services.studies.experiment import run_inproc


def test_square_wave_alternates_every_half_period():
    k = np.arange(130)
    r = np.array([square_wave(int(i)) for i in k])
    np.testing.assert_array_equal(r, np.where((k // 30) % 2 == 0, 1.0, -1.0))
    assert [square_wave(k, half_period=5, amplitude=2.5) for k in (0, 4, 5, 9, 10)] == [2.5, 2.5, -2.5, -2.5, 2.5]


@pytest.mark.parametrize("n, nb", [(1, 1), (1, 2), (2, 2), (2, 3), (3, 4)])
def test_initial_guess_is_a_stable_unit_gain_plant(n, nb):
    st = ArxStructure(n, nb)
    theta = initial_guess(st)
    A, B = st.split(theta)
    assert theta.shape == (n + nb,)
    np.testing.assert_allclose(np.roots(A), 0.5, atol=1e-4)  # every pole at 0.5 (n-fold root)
    assert B.sum() / A.sum() == pytest.approx(1.0, rel=1e-14)
    np.testing.assert_allclose(B[1 : n + 1], B[1])  # gain split evenly over the first n terms
    assert np.all(B[n + 1 :] == 0.0)  # model 2's extra term starts at zero
    # same plant for both models
    np.testing.assert_array_equal(initial_guess(arx_model(n, 2))[: 2 * n], initial_guess(arx_model(n, 1)))


def test_initial_guess_pole_parameter():
    A, B = ArxStructure(2, 2).split(initial_guess(ArxStructure(2, 2), pole=0.8))
    np.testing.assert_allclose(A, [1.0, -1.6, 0.64], rtol=1e-14)
    assert B.sum() == pytest.approx(A.sum(), rel=1e-14)


@pytest.fixture(scope="module")
def first_ref_model1():
    return run_inproc(Scenario("first", "ref", 1))


def test_noise_free_loop_identifies_the_plant(first_ref_model1):
    log = first_ref_model1
    p = log.params()
    assert set(p) == {"a1", "b1"}
    # Table 3, Ref., model 1: -0.869 / 0.131
    assert p["a1"] == pytest.approx(-0.869, abs=0.005)
    assert p["b1"] == pytest.approx(0.131, abs=0.005)
    # and, sharper, the exact discretisation (9) of eq. (1) at h = 2.8 s
    pr = preset("first")
    d = discretize(pr.plant, pr.h, pr.ref_delay)
    assert p["a1"] == pytest.approx(-d.Phi[0, 0], abs=1e-3)
    assert p["b1"] == pytest.approx((d.Gamma0 + d.Gamma1)[0, 0], abs=1e-3)
    # the first estimate is far from it: the loop really learned
    assert abs(log.theta[0, 0] + 0.869) > 0.05 or abs(log.theta[0, 1] - 0.131) > 0.05


def test_noise_free_loop_tracks_the_reference(first_ref_model1):
    log = first_ref_model1
    assert log.y.size == 83 and log.singular == 0
    np.testing.assert_array_equal(log.r, [square_wave(int(k)) for k in log.k])
    np.testing.assert_allclose(log.t, 2.8 * log.k, rtol=1e-12)
    np.testing.assert_allclose(log.tau, 8.2e-3, rtol=1e-9)  # the ref profile
    # after adaptation, the output settles on the reference by the end of each half period
    for k_end in (29, 59, 82):
        assert log.y[k_end] == pytest.approx(log.r[k_end], abs=0.01)


def test_model_2_extra_term_is_small_without_jitter():
    p = run_inproc(Scenario("first", "ref", 2)).params()
    # Table 3, Ref., model 2: -0.869, 0.130, 0.001
    assert p["a1"] == pytest.approx(-0.869, abs=0.005)
    assert p["b1"] == pytest.approx(0.130, abs=0.005)
    assert abs(p["b2"]) < 0.005


def test_second_order_loop_identifies_the_plant():
    p = run_inproc(Scenario("second", "ref", 1)).params()
    # Tables 4 and 5, T row: -1.699, 0.848, 0.076, 0.072
    for name, value in (("a1", -1.699), ("a2", 0.848), ("b1", 0.076), ("b2", 0.072)):
        assert p[name] == pytest.approx(value, abs=0.01), name


def test_reference_is_the_configurations_square_wave():
    from dataclasses import replace

    from jitterloop.services.loop.scenario import Scenario

    cfg = replace(Scenario("first", "ref", 2).controller_config(), half_period=4, reference_amplitude=-2.0)
    assert [cfg.reference(k) for k in (0, 3, 4, 7, 8)] == [-2.0, -2.0, 2.0, 2.0, -2.0]
    assert Scenario("first", "ref", 2, half_period=7).controller_config().half_period == 7
    assert Scenario("first", "ref", 2).controller_config().half_period == 30
