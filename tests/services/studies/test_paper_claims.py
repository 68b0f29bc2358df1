"""The paper's claims, checked over 20 seeds on the in-process runtime.

Issue "Foundation", Must show: Ref rows at the paper's 33.3 and 6.2; model 2's
denominators at theory; its numerator sum at the zero-delay B(1) with the
split moving to the later terms as the mean delay grows; model 1 losing the
first-order plant under gam while model 2 stays bounded; the second-order
loop stable everywhere.
"""

import math

import numpy as np
import pytest

from jitterloop.analysis.paper import PAPER_ISE
from jitterloop.services.studies.reproduce import reproduce, theory_block

SEEDS = 20


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("claims")
    return reproduce(SEEDS, out, progress=False, transport="inproc", record=False)


def _rows(report, plant, delay, model):
    rows = [r for r in report["runs"] if (r["plant"], r["delay"], r["model"]) == (plant, delay, model)]
    assert len(rows) == SEEDS
    return rows


@pytest.mark.parametrize("plant", ["first", "second"])
def test_ref_ise_within_2_percent_of_the_paper_and_1_percent_between_models(report, plant):
    med = [np.median([r["ise"] for r in _rows(report, plant, "ref", m)]) for m in (1, 2)]
    paper = PAPER_ISE[plant]["ref"][0]
    for m in med:
        assert abs(m - paper) <= 0.02 * paper
    assert abs(med[1] - med[0]) <= 0.01 * med[0]


@pytest.mark.parametrize("plant", ["first", "second"])
@pytest.mark.parametrize("delay", ["ref", "rd75", "rd100", "gam"])
def test_model2_denominator_at_theory_and_numerator_sum_at_B1(report, plant, delay):
    theory = report["theory"][plant]
    zd = theory["zero_delay"]
    B1 = sum(v for k, v in zd.items() if k.startswith("b"))
    rows = _rows(report, plant, delay, 2)
    for name in (k for k in zd if k.startswith("a")):
        assert abs(np.median([r["params"][name] for r in rows]) - zd[name]) <= 0.01, name
    sums = np.median([sum(v for k, v in r["params"].items() if k.startswith("b")) for r in rows])
    assert abs(sums - B1) <= 0.01


@pytest.mark.parametrize("plant", ["first", "second"])
def test_model2_split_moves_to_later_terms_as_the_mean_delay_grows(report, plant):
    theory = report["theory"][plant]["model2"]
    last = "b2" if plant == "first" else "b3"
    order = ["ref", "rd75", "rd100", "gam"]  # mean delay grows along this list
    expected = [theory[d][last] for d in order]
    assert expected == sorted(expected)
    measured = [np.median([r["params"][last] for r in _rows(report, plant, d, 2)]) for d in order]
    assert measured == sorted(measured)
    for d, m, e in zip(order, measured, expected):
        assert abs(m - e) <= 0.02, (d, m, e)


def test_first_order_gam_model1_loses_control_model2_stays_bounded(report):
    m1 = _rows(report, "first", "gam", 1)
    lost = [r["diverged"] or (r["ise"] is not None and r["ise"] > 1000) for r in m1]
    assert sum(lost) >= 0.9 * SEEDS
    m2 = _rows(report, "first", "gam", 2)
    assert not any(r["diverged"] for r in m2)
    assert max(r["ise"] for r in m2) < 100


def test_second_order_all_runs_stable(report):
    rows = [r for r in report["runs"] if r["plant"] == "second"]
    assert len(rows) == 8 * SEEDS
    assert not any(r["diverged"] for r in rows)
    assert all(math.isfinite(r["ise"]) and r["ise"] < 20 for r in rows)


def test_theory_block_holds_the_papers_T_rows():
    t = theory_block()
    assert round(t["first"]["zero_delay"]["a1"], 3) == -0.869
    assert [round(t["second"]["zero_delay"][k], 3) for k in ("a1", "a2", "b1", "b2")] == [-1.699, 0.848, 0.076, 0.072]
