"""The offset check (:mod:`jitterloop.analysis.diagnose.effects.offset_check`) against Monte Carlo draws.

Under AR(1) noise with no offset, the t value of a fitted constant (with
Bartlett's effective samples) is close to standard normal, where the white
formula is several times too wide; a real offset of the noise's size stands
far out; the doctest checks the white formula against the plain mean's
standard error.
"""

import doctest

import numpy as np
from scipy.signal import lfilter

import jitterloop.analysis.diagnose.effects.offset_check as offset_check
from jitterloop.analysis.diagnose.effects.offset_check import OFFSET_Z, OffsetCheck, coefficient_t


def _t_values(offset, pole, draws=300, n=600):
    ts = []
    M = np.ones((n, 1))
    for seed in range(draws):
        rng = np.random.default_rng(seed)
        e = lfilter([np.sqrt(1 - pole**2)], [1.0, -pole], rng.normal(size=n + 200))[200:]
        y = offset + 0.1 * e
        c = float(np.mean(y))
        ts.append(coefficient_t(M, y - c, c))
    return np.array(ts)


def test_t_is_about_standard_normal_under_coloured_noise():
    for pole in (0.0, 0.9):
        t = _t_values(0.0, pole)
        # Bartlett's truncated sum under-counts a strong colour a little: the spread is up to 30 % wide
        assert abs(t.mean()) < 0.2 and 0.8 < t.std() < 1.35, (pole, t.mean(), t.std())
        assert np.mean(np.abs(t) > OFFSET_Z) < 0.03, (pole, np.mean(np.abs(t) > OFFSET_Z))


def test_a_real_offset_stands_out_and_the_folds_combine():
    t = _t_values(0.1, 0.0, draws=20)  # an offset of the noise's size, white: t about sqrt(600)
    assert np.all(t > 15)
    check = OffsetCheck()
    # two folds at t = 2.4 each combine to 3.39 (passes); 2.4 and 2.2 to 3.25 (fails), as two independent z
    assert check.held_out_check([{"offset_t": 2.4}, {"offset_t": 2.4}]) == ""
    assert "does not stand out" in check.held_out_check([{"offset_t": 2.4}, {"offset_t": 2.2}])
    assert check.held_out_check([{"offset_t": -2.4}, {"offset_t": -2.4}]) == ""  # the sign does not matter


def test_doctests():
    assert doctest.testmod(offset_check).failed == 0
