"""The precomputed per-interval flows of the force effects against their general routes.

``CoulombFriction.flow`` (sub-grid guards, Brent refinement, matrix
exponentials) and ``StateNonlinearity.flow`` (numpy Runge-Kutta) are the
references; the kernels (one stacked product per switch-free interval, the
first-order closed form with the switch time ``-log1p(a x / (b ue)) / a``,
float Runge-Kutta) must give the same states and modes from random states,
modes and inputs, switches included. The vectorised schedule of
``simulate`` is checked against the event-by-event :class:`EffectStepper`.
"""

import numpy as np
import pytest

from jitterloop.plant.effects import (
    AsymmetricFriction,
    Backlash,
    CoulombFriction,
    DeadTime,
    EffectError,
    EffectStepper,
    Saturation,
    StateNonlinearity,
    augmented_plant,
    simulate,
)
from jitterloop.plant.effects.coulomb_friction import STUCK
from jitterloop.plant.lti import LtiPlant

FIRST = LtiPlant((2.0,), (0.5, 1.0))
SECOND = LtiPlant((1.5,), (1.0, 0.5, 1.5))
THIRD = LtiPlant((1.0, 2.0), (1.0, 1.2, 4.0, 1.0))  # relative degree two: a velocity dy/dt


@pytest.mark.parametrize("plant, h", [(FIRST, 0.05), (SECOND, 0.33), (THIRD, 0.2)])
@pytest.mark.parametrize("effect", [CoulombFriction(0.4), AsymmetricFriction(0.6, 0.2, viscous=0.3)])
def test_friction_kernel_equals_flow(plant, h, effect):
    p = augmented_plant(plant, [effect])
    rng = np.random.default_rng(11)
    switched = 0
    for dt in (h, 0.37 * h):
        k = effect.kernel(p, dt)
        for _ in range(150):
            mode = int(rng.choice([-1, STUCK, 1]))
            x = rng.normal(size=p.order) * rng.choice([0.01, 0.3, 2.0])
            if mode == STUCK or rng.random() < 0.2:
                cv = effect.velocity_row(p)
                x = x - (cv @ x) * cv / (cv @ cv)  # at rest
            u = float(rng.normal() * 1.2)
            x_ref, m_ref = effect.flow(p, x, mode, u, dt)
            x_k, m_k = k.step(x, mode, u)
            assert m_k == m_ref
            assert np.max(np.abs(x_k - x_ref)) <= 1e-10 * (1.0 + np.max(np.abs(x_ref)))
            switched += m_ref != (np.sign(effect.velocity_row(p) @ x) or mode)
    assert switched > 20  # the draws do cross mode switches


@pytest.mark.parametrize("plant, h", [(FIRST, 0.05), (SECOND, 0.33), (THIRD, 0.2)])
@pytest.mark.parametrize("k3, c3", [(0.8, 0.0), (-0.3, 0.5)])
def test_cubic_kernel_equals_flow(plant, h, k3, c3):
    if plant.order == 1 and c3:
        c3 = 0.0  # cubic damping of a first-order plant acts on y itself: covered by k3
    effect = StateNonlinearity(k3, c3)
    rng = np.random.default_rng(12)
    k = effect.kernel(plant, h)
    for _ in range(100):
        x = rng.normal(size=plant.order) * rng.choice([0.1, 1.0, 3.0])
        u = float(rng.normal() * 2.0)
        try:
            x_ref, _ = effect.flow(plant, x, 0, u, h)
        except EffectError:  # a softening spring past its turning point: both routes say so
            with pytest.raises(EffectError, match="diverged"):
                k.step(x, 0, u)
            continue
        x_k, _ = k.step(x, 0, u)
        assert np.max(np.abs(x_k - x_ref)) <= 1e-12 * (1.0 + np.max(np.abs(x_ref)))


def _stepper_run(plant, h, u, effects, x0, u_init):
    st = EffectStepper(plant, h, effects, x0=x0, u_init=u_init)
    ys = []
    for v in u:
        ys.append(st.output())
        st.command(v)
    return np.array(ys), np.array(st.applied).reshape(-1, 2)


@pytest.mark.parametrize("plant, h", [(FIRST, 0.05), (SECOND, 0.33)])
@pytest.mark.parametrize("effects", [
    [CoulombFriction(0.3)],
    [CoulombFriction(0.2), DeadTime(0.37 * 0.33)],
    [AsymmetricFriction(0.4, 0.1, viscous=0.2), DeadTime(2.6 * 0.33), Backlash(0.2)],
    [StateNonlinearity(0.5), Saturation(-1.0, 0.8), DeadTime(0.33)],
])
def test_vectorised_schedule_equals_the_stepper(plant, h, effects):
    rng = np.random.default_rng(13)
    u = np.repeat(rng.normal(size=30), 4)
    x0 = 0.2 * rng.normal(size=augmented_plant(plant, effects).order)
    run = simulate(plant, h, u, effects, x0=x0, u_init=0.3)
    y_ref, ev = _stepper_run(plant, h, u, effects, x0, 0.3)
    assert np.max(np.abs(run.y_clean - y_ref)) < 1e-12 * (1.0 + np.max(np.abs(y_ref)))
    assert np.array_equal(run.t_apply, ev[:, 0]) and np.array_equal(run.u_apply, ev[:, 1])
