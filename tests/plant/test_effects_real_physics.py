"""Input offset, asymmetric friction with a viscous mismatch, cubic stiffness / damping (issue 11 item 4),
each against an independent route: ``scipy.integrate.solve_ivp`` on a fine grid (the friction one through
a smooth, very steep ``tanh`` approximation of the sign, which converges to the Filippov solution while
the body slides), or a closed form."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from jitterloop.plant.effects import (
    AsymmetricFriction,
    CoulombFriction,
    EffectError,
    InputOffset,
    StateNonlinearity,
    make_effect,
    simulate,
    simulate_sampled,
)
from jitterloop.plant.lti import LtiPlant

H = 0.05


def _ivp(f, x0, u, h, max_step):
    x = np.asarray(x0, float)
    ys = [x]
    for uk in u[:-1]:
        sol = solve_ivp(lambda t, s: f(s, uk), (0.0, h), x, method="DOP853", rtol=1e-10, atol=1e-12,
                        max_step=max_step)
        x = sol.y[:, -1]
        ys.append(x)
    return np.array(ys)


def test_input_offset_is_the_response_to_u_plus_offset():
    p = LtiPlant((2.0,), (0.5, 1.0))
    u = np.random.default_rng(0).normal(size=200)
    a = simulate(p, H, u, [InputOffset(0.3)]).y
    b = simulate(p, H, u + 0.3).y
    c = simulate_sampled(p, H, u, [InputOffset(0.3)])
    assert np.allclose(a, b, atol=1e-12) and np.allclose(a, c, atol=1e-10)
    assert make_effect("input_offset", offset=-1.0).parameters == {"offset": -1.0}


def test_asymmetric_friction_equal_levels_is_coulomb_friction():
    p = LtiPlant((2.0,), (0.5, 1.0))
    u = np.repeat(np.random.default_rng(1).normal(size=40), 6)
    a = simulate(p, H, u, [AsymmetricFriction(0.3, 0.3)]).y
    b = simulate(p, H, u, [CoulombFriction(0.3)]).y
    assert np.allclose(a, b, atol=1e-12)


@pytest.mark.parametrize("plant, x_of", [
    (LtiPlant((2.0,), (0.5, 1.0)), lambda x: x[0]),  # velocity = output
    (LtiPlant((1.0,), (1.0, 0.4, 2.0)), None),  # position plant, velocity = dy/dt
])
def test_asymmetric_friction_with_viscous_against_solve_ivp(plant, x_of):
    """Sliding only (a large input keeps the velocity away from zero except at sign changes of u)."""
    rng = np.random.default_rng(2)
    u = np.repeat(np.where(rng.random(12) < 0.5, -1.0, 1.0) * rng.uniform(2.0, 3.0, 12), 20)
    fp, fn, b = 0.4, 0.15, 0.3
    y = simulate(plant, H, u, [AsymmetricFriction(fp, fn, viscous=b)]).y
    A, B, C = plant.A, plant.B[:, 0], plant.C[0]
    cv = C if plant.order == 1 else C @ A
    eps = 1e-4

    def f(x, uk):
        v = cv @ x
        fric = fp * 0.5 * (1 + np.tanh(v / eps)) - fn * 0.5 * (1 - np.tanh(v / eps))
        return A @ x + B * (uk - fric - b * v)

    xs = _ivp(f, np.zeros(plant.order), u, H, max_step=H / 20)
    assert np.max(np.abs(y - xs @ C)) < 2e-3 * np.max(np.abs(y))


def test_viscous_term_keeps_the_state_convention():
    p = LtiPlant((1.0,), (1.0, 0.4, 2.0))
    q = AsymmetricFriction(0.0, 0.0, viscous=0.5).augment(p)
    assert q.den == pytest.approx((1.0, 0.9, 2.0)) and q.num == p.num
    with pytest.raises(EffectError, match="fc_neg"):
        AsymmetricFriction(0.1, -0.2)


@pytest.mark.parametrize("k3, c3", [(3.0, 0.0), (2.0, 0.8), (-0.5, 0.0)])
def test_duffing_against_solve_ivp(k3, c3):
    """x'' + 1.2 x' + 4 x + k3 x^3 + c3 x'^3 = u, sampled under a zero-order hold."""
    p = LtiPlant((1.0,), (1.0, 1.2, 4.0))
    rng = np.random.default_rng(3)
    u = np.repeat(rng.normal(0.0, 2.0, 30), 10)
    y = simulate(p, H, u, [StateNonlinearity(k3, c3)]).y

    def f(s, uk):
        return [s[1], uk - 1.2 * s[1] - 4.0 * s[0] - k3 * s[0] ** 3 - c3 * s[1] ** 3]

    xs = _ivp(f, [0.0, 0.0], u, H, max_step=H / 4)
    assert np.max(np.abs(y - xs[:, 0])) < 1e-6 * np.max(np.abs(xs[:, 0]))


def test_third_order_cubic_stiffness_against_solve_ivp():
    """A stiff companion form (coefficients in the thousands, as the coupled drives' model): the balanced
    coordinates the Runge-Kutta flow runs in give the same trajectory as solve_ivp on the plant's own ODE."""
    a2, a1, a0, b0, k3 = 11.45, 475.1, 3114.3, 5737.7, 0.05
    p = LtiPlant((b0,), (1.0, a2, a1, a0))
    rng = np.random.default_rng(5)
    h = 0.02
    u = np.repeat(rng.normal(0.0, 1.0, 20), 5)
    y = simulate(p, h, u, [StateNonlinearity(k3)]).y

    def f(s, uk):  # y''' + a2 y'' + a1 y' + a0 y = b0 (u - k3 y^3), y the output and its derivatives
        return [s[1], s[2], b0 * (uk - k3 * s[0] ** 3) - a0 * s[0] - a1 * s[1] - a2 * s[2]]

    xs = _ivp(f, [0.0, 0.0, 0.0], u, h, max_step=h / 8)
    assert np.max(np.abs(y - xs[:, 0])) < 1e-6 * np.max(np.abs(xs[:, 0]))


def test_cubic_damping_needs_a_velocity():
    p = LtiPlant((1.0, 1.0), (1.0, 1.0, 2.0))  # relative degree one
    with pytest.raises(EffectError, match="relative degree"):
        simulate(p, H, np.ones(4), [StateNonlinearity(1.0, c3=1.0)])
