"""``located`` of an intermittent effect: where it acts on the signal, against the true active samples."""

import numpy as np
import pytest

from jitterloop.plant.effects import make_effect

from jitterloop.analysis.diagnose.core import diagnose
from jitterloop.analysis.diagnose.effects import registered
from jitterloop.analysis.diagnose.located import (
    interval_mask,
    intervals,
    located_counts,
    precision_recall,
    stuck_mask,
)
from jitterloop.analysis.diagnose.simulation import Segment
from jitterloop.analysis.diagnose.table import INTERMITTENT, located_case, located_rows, true_active, true_run


def _brute_counts(p, q, m):
    """Precision and recall hits by a double loop over the samples."""
    n = len(p)
    hit_p = sum(1 for k in range(n) if p[k] and any(q[j] for j in range(max(0, k - m), min(n, k + m + 1))))
    hit_t = sum(1 for k in range(n) if q[k] and any(p[j] for j in range(max(0, k - m), min(n, k + m + 1))))
    return hit_p, int(np.sum(p)), hit_t, int(np.sum(q))


@pytest.mark.parametrize("seed", range(5))
def test_counts_equal_a_brute_force_double_loop(seed):
    rng = np.random.default_rng(seed)
    p = rng.random(300) < 0.05
    q = rng.random(300) < 0.08
    for m in (0, 1, 3, 7):
        assert located_counts(p, q, tolerance=m) == _brute_counts(p, q, m)


def test_intervals_and_their_samples_are_inverse_and_merge_short_gaps():
    rng = np.random.default_rng(3)
    m = rng.random(500) < 0.1
    t = 0.25 * np.arange(500) + 10.0
    assert np.array_equal(interval_mask(intervals(m, t, 0.25, merge_gap=0), t, 0.25), m)
    merged = interval_mask(intervals(m, t, 0.25), t, 0.25)
    assert np.all(merged >= m)
    # what merging adds are gaps of at most two samples between active ones
    added = np.flatnonzero(merged & ~m)
    idx = np.flatnonzero(m)
    assert all(np.min(np.abs(idx - k)) <= 2 for k in added)
    res = rng.normal(size=500)
    w = intervals(m, t, 0.25, residual=res)
    shares = [float(np.sum(res[interval_mask([x], t, 0.25)] ** 2) / np.sum(res ** 2)) for x in w]
    assert np.allclose([x.share for x in w], shares)


def test_precision_recall_conventions():
    assert precision_recall([(0, 0, 0, 5)]) == (1.0, 0.0)
    assert precision_recall([(2, 4, 1, 2), (2, 4, 3, 6)]) == (0.5, 0.5)


def test_a_non_intermittent_effect_keeps_the_energy_windows():
    c = located_case("dead_zone", "motor", "open", 0)
    seg = Segment(c.model.plant, c.data.h, c.data.u, c.data.y)
    for name in ("gain_mismatch", "actuator_lag", "sensor_offset", "variable_delay"):
        hooks = registered(name)
        assert hooks.active(hooks.fit(seg), seg) is None


@pytest.mark.parametrize("effect", ["saturation", "dead_zone", "backlash"])
@pytest.mark.parametrize("loop", ["open", "closed"])
def test_input_map_hooks_on_the_true_effect_are_the_simulated_truth(effect, loop):
    """The hook's formula on the true parameters against the applied values of the exact simulation."""
    c = located_case(effect, "motor", loop, 0)
    seg = Segment(c.model.plant, c.data.h, c.data.u, c.data.y)
    mask = registered(effect).active((make_effect(effect, **c.parameters),), seg)
    truth = true_active(c)
    assert truth.any() and np.array_equal(mask, truth)


@pytest.mark.parametrize("effect, plant, loop", [("coulomb_friction", "second", "open"),
                                                 ("coulomb_friction", "first", "closed"),
                                                 ("asymmetric_friction", "second", "open")])
def test_sticking_by_modes_is_sticking_by_zero_velocity(effect, plant, loop):
    """The stepper's sticking mode against the true velocity being exactly zero (an independent reading)."""
    c = located_case(effect, plant, loop, 0)
    seg = Segment(c.model.plant, c.data.h, c.data.u, c.data.y)
    by_mode = stuck_mask(seg, [make_effect(effect, **c.parameters)], x0=None, u_init=0.0)
    truth = true_active(c)
    assert truth.sum() >= 5
    assert np.sum(by_mode != truth) <= max(1, 0.03 * truth.sum())


def test_the_replayed_truth_is_the_generator_s_trajectory():
    """The noise the truth leaves is the generator's: its spread is the case's noise level."""
    for effect in ("backlash", "coulomb_friction", "packet_loss"):
        c = located_case(effect, "motor", "closed", 0)
        noise = c.data.y - true_run(c)["y_clean"]
        assert abs(np.std(noise) / c.noise_std - 1.0) < 0.1


def test_core_reports_where_the_chosen_dead_zone_acts():
    c = located_case("dead_zone", "motor", "closed", 0)
    d = diagnose(c.data, c.model, candidates=("dead_zone",))
    assert d.effect == "dead_zone"
    inside = np.abs(c.data.u) < d.parameters["width"]
    assert [(w.t_start, w.t_end) for w in d.located] == \
        [(w.t_start, w.t_end) for w in intervals(inside, c.data.t, c.data.h)]


#: The fixed cases of the located measure: every seed-0 plant and loop for the input maps; for friction the
#: configurations where it acts on at least 1 % of the samples (on the motor it sticks on 1-3 samples of 1200).
LOCATED_SETS = {
    "saturation": [(p, lo) for p in ("first", "second", "motor") for lo in ("open", "closed")],
    "dead_zone": [(p, lo) for p in ("first", "second", "motor") for lo in ("open", "closed")],
    "backlash": [(p, lo) for p in ("first", "second", "motor") for lo in ("open", "closed")],
    "coulomb_friction": [("second", "open"), ("second", "closed")],
    "asymmetric_friction": [("second", "open")],
    "packet_loss": [(p, lo) for p in ("first", "second", "motor") for lo in ("open", "closed")],
}

#: Measured short of 0.8, with the reason (docs/diagnosis.md).
SHORT = {
    "asymmetric_friction": "recall 0.57 (precision 1.00): both fitted levels are about 7 % low, and sticking is a "
                           "threshold (with the true levels the same mask reaches recall 0.98)",
    "packet_loss": "recall 0.58 (precision 0.97): most losses in closed loop change the applied input by less than "
                   "the noise can show (median 0.15 against an input spread of 0.3-0.6); the decoder's MAP "
                   "decisions miss them",
}


@pytest.mark.parametrize("effect", INTERMITTENT)
def test_located_precision_and_recall_reach_0_8(effect, request):
    if effect in SHORT:
        request.applymarker(pytest.mark.xfail(reason=SHORT[effect], strict=True))
    rows = [r for p, lo in LOCATED_SETS[effect] for r in located_rows((effect,), (p,), (lo,))]
    precision, recall = precision_recall([r["counts"] for r in rows])
    assert precision >= 0.8 and recall >= 0.8, (precision, recall, [(r["case"], r["counts"]) for r in rows])
