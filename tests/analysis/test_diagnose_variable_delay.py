"""The variable-delay candidate's model: the expected output and the variance a random delay adds.

Both are checked against the exact event-driven simulation with random delays
(Monte Carlo over seeds) and the quadrature against a fine midpoint rule; the
likelihood's sum of squares against a brute-force search over the noise level.
"""

import numpy as np
import pytest

from jitterloop.analysis.diagnose.effects.variable_delay import heteroscedastic_sse, jitter_variance
from jitterloop.analysis.diagnose.simulation import Segment, predict
from jitterloop.plant.effects import DeadTime, VariableDelay, sampled_response, simulate
from jitterloop.plant.lti import LtiPlant

PLANT = LtiPlant((1.5,), (1.0, 0.5, 1.5))
H = 0.33


def _steps(n=60, seed=0):
    rng = np.random.default_rng(seed)
    change = rng.random(n) < 0.3
    change[0] = True
    return rng.normal(size=int(change.sum()))[np.cumsum(change) - 1]


def _monte_carlo(u, vd, runs, input_delay=0.0):
    extra = [DeadTime(input_delay)] if input_delay else []
    ys = np.array([simulate(PLANT, H, u, extra + [vd], seed=s, u_init=float(u[0])).y for s in range(runs)])
    return ys.mean(axis=0), ys.var(axis=0, ddof=1), ys.std(axis=0, ddof=1) / np.sqrt(runs)


@pytest.mark.parametrize("tau_mean, input_delay", [(0.165, 0.0), (0.08, 0.0), (0.2, 0.25)])
def test_quadrature_is_the_delay_average(tau_mean, input_delay):
    vd = VariableDelay(tau_mean)
    u = _steps()
    taus, w = vd.quadrature(H, input_delay)
    quad = sum(wi * sampled_response(PLANT, H, u, [DeadTime(input_delay + t)], u_init=u[0]).y_forced
               for t, wi in zip(taus, w))
    widest = 2 * min(tau_mean, H - tau_mean)
    grid = tau_mean - widest / 2 + widest * (np.arange(2000) + 0.5) / 2000
    fine = np.mean([sampled_response(PLANT, H, u, [DeadTime(input_delay + t)], u_init=u[0]).y_forced for t in grid],
                   axis=0)
    assert np.max(np.abs(quad - fine)) <= 1e-5 * np.max(np.abs(fine))


def test_expected_output_and_variance_match_monte_carlo():
    vd = VariableDelay(0.165)
    u = _steps()
    mean, var, se = _monte_carlo(u, vd, runs=800)
    seg = Segment(PLANT, H, u, mean.copy())
    # data equal to the Monte Carlo mean: the fitted x0 stays near rest and the prediction is the expectation
    y = predict(seg, (vd,))
    assert np.max(np.abs(y - mean)) <= 5 * np.max(se) + 1e-9
    v = jitter_variance(seg, vd)
    big = var > 0.1 * var.max()
    assert np.median(np.abs(v[big] / var[big] - 1.0)) < 0.08
    assert np.corrcoef(v, var)[0, 1] > 0.98
    # the mean dead time is a different model: it misses the expectation by more than the quadrature does
    y_dt = predict(seg, (DeadTime(0.165),))
    assert np.max(np.abs(y_dt - mean)) > 2 * np.max(np.abs(y - mean))


def test_heteroscedastic_sse_is_the_likelihood_optimum():
    rng = np.random.default_rng(3)
    v = rng.random(200) ** 3
    r = rng.normal(size=200) * np.sqrt(0.2 + v)
    got = heteroscedastic_sse(r, v)
    s2 = np.exp(np.linspace(np.log(1e-4), np.log(r @ r / r.size), 20001))
    nll = np.array([np.sum(np.log(s + v) + r * r / (s + v)) for s in s2])
    want = r.size * np.exp(nll.min() / r.size - 1.0)
    assert got == pytest.approx(want, rel=1e-6)
    assert got < r @ r  # the variance model helps where it should
    assert heteroscedastic_sse(r, np.zeros_like(r)) == pytest.approx(r @ r, rel=1e-9)


def test_a_given_delay_sequence_has_no_quadrature():
    from jitterloop.plant.effects import EffectError

    with pytest.raises(EffectError, match="no distribution"):
        VariableDelay(0.1, taus=(0.1, 0.2)).quadrature(H)
