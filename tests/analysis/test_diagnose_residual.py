"""Residual analysis against independent computations."""

import numpy as np

from jitterloop.analysis.diagnose.residual import (
    effective_samples,
    energy_windows,
    heteroscedasticity,
    lattice_step,
    located_windows,
    resid_test,
)


def test_resid_test_matches_numpy_correlate_and_passes_white_noise():
    rng = np.random.default_rng(0)
    e, u = rng.normal(size=2000), rng.normal(size=2000)
    r = resid_test(e, u)
    ec, uc = e - e.mean(), u - u.mean()
    full = np.correlate(ec, ec, "full")[ec.size - 1:] / (ec @ ec)
    assert np.allclose(r.acf, full[:26])
    assert np.isclose(r.xcf[25 + 3], np.sum(ec[3:] * uc[:-3]) / np.sqrt((ec @ ec) * (uc @ uc)))
    assert r.acf_outside <= 2 and r.xcf_outside <= 3 and np.isclose(r.band, 2.5758 / np.sqrt(2000), rtol=1e-4)
    ar = np.zeros(2000)
    for k in range(1, 2000):
        ar[k] = 0.9 * ar[k - 1] + e[k]
    assert not resid_test(ar, u).white


def test_effective_samples_of_ar1():
    rng = np.random.default_rng(1)
    e = rng.normal(size=20000)
    x = np.zeros_like(e)
    for k in range(1, e.size):
        x[k] = 0.8 * x[k - 1] + e[k]
    assert abs(effective_samples(x) / e.size - (1 - 0.8) / (1 + 0.8)) < 0.03
    assert effective_samples(e) > 0.9 * e.size


def test_windows_locate_a_burst():
    t = np.arange(1000.0)
    res = np.random.default_rng(2).normal(size=1000) * 0.1
    res[600:650] += 3.0
    spans = located_windows(energy_windows(t, res))
    assert spans and spans[0].t_start <= 600 and spans[0].t_end >= 650 and spans[0].share > 0.8


def test_heteroscedasticity_sees_du_scaled_noise_only():
    rng = np.random.default_rng(3)
    du = rng.normal(size=3000)
    plain = rng.normal(size=3000)
    scaled = plain.copy()
    scaled[1:] = plain[1:] * (0.5 + np.abs(du[:-1]))
    assert heteroscedasticity(scaled, du, [1]) < 1e-6
    assert heteroscedasticity(plain, du, [1]) > 0.01


def test_lattice_step():
    y = 0.2 * np.round(np.random.default_rng(4).normal(size=500) * 10) + 14.0
    assert np.isclose(lattice_step(y), 0.2)
    assert lattice_step(np.random.default_rng(5).normal(size=500)) is None


def test_ma_whiten_recovers_white_noise_of_a_known_ma_filter():
    """Innovations of white noise through A(q) = (1 - 0.9 q^-1)(1 - 0.8 q^-1): the inverse filter returns it."""
    from scipy.signal import lfilter

    from jitterloop.analysis.diagnose.residual import ma_whiten

    rng = np.random.default_rng(6)
    w = rng.normal(size=4000)
    a = np.convolve([1.0, -0.9], [1.0, -0.8])
    e = lfilter(a, [1.0], w)
    back = ma_whiten(e, 2)
    assert np.corrcoef(back[200:], w[200:])[0, 1] > 0.99  # the known inverse, up to the start-up
    assert resid_test(back[200:], rng.normal(size=3800)).acf_outside <= 2


def test_heteroscedasticity_holds_its_size_on_ma_innovations_and_sees_jitter_through_them():
    """Innovations of white measurement noise (MA through A(q)) plus a du-scaled random part."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(7)
    n = 1200
    a = np.convolve([1.0, -0.92], [1.0, -0.85])
    du = np.where(rng.random(n) < 0.2, rng.normal(0.0, 1.4, n), 0.0)
    false_alarms = 0
    for trial in range(20):
        noise = rng.normal(size=n)
        false_alarms += heteroscedasticity(lfilter(a, [1.0], noise), du, [1, 2, 3]) < 0.01
    assert false_alarms <= 1  # about 1 % size: 20 trials, at most one below 0.01
    noise, z = rng.normal(size=n), rng.normal(size=n)
    # the delay jitter du(k) (tau_k - tau_mean) enters the equation error through B(q), the noise through A(q)
    e = lfilter(a, [1.0], noise) + lfilter([0.0, 0.6, 0.4], [1.0], 0.5 * du * z)
    assert heteroscedasticity(e, du, [1, 2, 3]) < 1e-3
    assert heteroscedasticity(e, du, [1, 2, 3], ma_order=0) > 0.01  # unwhitened, the MA noise hides it
