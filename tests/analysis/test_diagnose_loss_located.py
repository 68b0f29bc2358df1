"""Where the lost commands were (``located`` of packet loss): exact refinement and likely windows, by brute force."""

import numpy as np
import pytest

from jitterloop.analysis.diagnose.effects.loss_located import applied_of, likely_windows, log_posterior, refine_losses


def _small_case(seed, n=10, snr=6.0):
    rng = np.random.default_rng(seed)
    g = 0.8 ** np.arange(8) * rng.uniform(0.5, 1.5)
    u = np.round(rng.normal(size=n), 1)
    truth = rng.random(n) < 0.3
    truth[0] = False
    sigma = 1.0 / snr
    a = applied_of(u, truth)
    d = int(rng.integers(0, 2))
    y_err = np.zeros(n)
    for k in range(n):  # the output error by a double loop over the pulse response (independent of np.convolve)
        for j in range(g.size):
            if k + j + d < n:
                y_err[k + j + d] += (a[k] - u[k]) * g[j]
    r0 = y_err + sigma * rng.normal(size=n)
    return u, r0, g, d, sigma ** 2, truth, y_err


@pytest.mark.parametrize("seed", range(6))
def test_log_posterior_is_the_gaussian_error_of_the_double_loop(seed):
    u, r0, g, d, s2, truth, y_err = _small_case(seed)
    p = 0.2
    k = int(truth.sum())
    expected = -np.sum((r0 - y_err) ** 2) / (2 * s2) + k * np.log(p) + (u.size - k) * np.log(1 - p)
    assert log_posterior(u, r0, g, d, s2, p, truth) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_refinement_is_a_local_optimum_no_worse_than_its_start(seed):
    u, r0, g, d, s2, truth, _ = _small_case(seed, n=14, snr=3.0)
    p = 0.25
    start = np.zeros(u.size, bool)
    out = refine_losses(u, r0, g, d, s2, p, start)
    best = log_posterior(u, r0, g, d, s2, p, out)
    assert best >= log_posterior(u, r0, g, d, s2, p, start) - 1e-9
    for k in range(u.size):  # no single flip, recomputed from scratch, does better
        flipped = out.copy()
        flipped[k] = not flipped[k]
        assert log_posterior(u, r0, g, d, s2, p, flipped) <= best + 1e-9


@pytest.mark.parametrize("seed", range(5))
def test_refinement_from_the_truth_stays_there_at_high_signal_to_noise(seed):
    """Where every loss stands far out of the noise, the true pattern's applied input is a fixed point."""
    u, r0, g, d, s2, truth, _ = _small_case(seed, n=10, snr=200.0)
    out = refine_losses(u, r0, g, d, s2, 0.3, truth)
    assert np.array_equal(applied_of(u, out), applied_of(u, truth))


@pytest.mark.parametrize("seed", range(5))
def test_likely_windows_by_brute_force(seed):
    rng = np.random.default_rng(seed)
    q = np.where(rng.random(60) < 0.4, rng.random(60), 0.0)
    for m in (0, 1, 3):
        got = likely_windows(q, m)
        for k in range(q.size):
            lo, hi = max(0, k - m), min(q.size, k + m + 1)
            p_none = np.prod([1 - q[j] for j in range(lo, hi)])
            peak = q[k] > 0 and all(q[k] >= q[j] for j in range(lo, hi))
            assert got[k] == (peak and 1 - p_none > 0.5), (m, k)
