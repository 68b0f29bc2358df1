"""The strongest missing term (FROLS over the library) and the plausibility limits (issue 11 items 5-6)."""

import numpy as np
import pytest
from scipy.signal import lfilter

from jitterloop.plant.lti import LtiPlant

from jitterloop.analysis.diagnose import NominalModel, dataset_from_arrays, diagnose
from jitterloop.analysis.diagnose.effects import Ranges, registered
from jitterloop.analysis.diagnose.missing import LIBRARY, frols, input_side_regressors, library
from jitterloop.plant.effects import simulate


def test_frols_finds_the_planted_term_and_its_err_is_a_projected_r2():
    rng = np.random.default_rng(0)
    n, h = 800, 0.05
    u = np.repeat(rng.normal(size=n // 8), 8)
    y = lfilter([0.1], [1.0, -0.9], u)
    b, a = [0.1], [1.0, -0.9]
    regs = input_side_regressors(u, y, h, b, a)
    assert set(regs) == set(LIBRARY)
    base = np.column_stack([np.ones(n), 0.9 ** np.arange(n)])
    r = 0.7 * regs["y^3"] + 0.2 * regs["|u|"] + 0.01 * rng.normal(size=n)
    terms = frols(r, regs, base=base)
    assert terms[0].term == "y^3" and terms[1].term == "|u|"
    # independent route: the first ERR is the R^2 of r on [base, column] beyond the base alone
    def sse(M):
        c, *_ = np.linalg.lstsq(M, r, rcond=None)
        return float(np.sum((r - M @ c) ** 2))
    s0 = sse(base)
    s1 = sse(np.column_stack([base, regs["y^3"]]))
    assert terms[0].err == pytest.approx((s0 - s1) / s0, rel=1e-9)
    assert sum(t.err for t in terms) <= 1.0 + 1e-12


def test_library_terms():
    lib = library([1.0, -2.0], [2.0, 4.0], 0.5)
    assert lib["y*u"].tolist() == [2.0, -8.0] and lib["dy"].tolist() == [4.0, 4.0]


def test_plausibility_limits_say_why():
    r = Ranges(u_max=2.0, u_span=3.0, y_span=1.0, duration=100.0)
    assert "outside 0.1-10" in registered("gain_mismatch").implausible({"gain_ratio": 20.0}, r)
    assert registered("gain_mismatch").implausible({"gain_ratio": 0.5}, r) == ""
    assert "larger than the output's span" in registered("sensor_offset").implausible({"offset": -5.0}, r)
    assert "larger than the input's span" in registered("input_offset").implausible({"offset": 4.0}, r)
    assert "tenth of the record" in registered("dead_time").implausible({"delay": 11.0}, r)
    assert "above the input's range" in registered("coulomb_friction").implausible({"fc": 2.5}, r)
    assert "above the input's range" in registered("asymmetric_friction").implausible(
        {"fc_pos": 0.1, "fc_neg": 2.5, "viscous": 0.0}, r)


def test_an_implausible_gain_is_not_a_finding_and_the_text_says_why():
    rng = np.random.default_rng(3)
    p = LtiPlant((2.0,), (0.5, 1.0))
    h, n = 0.05, 800
    u = np.repeat(rng.normal(size=n // 8), 8)
    y = 20.0 * simulate(p, h, u).y + 0.05 * rng.normal(size=n)
    d = diagnose(dataset_from_arrays(h * np.arange(n), u, y), NominalModel(p), candidates=("gain_mismatch",))
    assert d.effect == "none"
    assert "Rejected as not physical" in d.explanation and "gain ratio 20" in d.explanation
    assert d.to_dict()["unexplained"]["terms"]  # the residual is G u: structure left, and a term named
