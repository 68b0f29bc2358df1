"""The initial state of a model whose sensor folds the output (``absolute_output``), against the known truth."""

import numpy as np
import pytest

from jitterloop.plant.effects import AbsoluteOutput, SensorOffset, sampled_response
from jitterloop.plant.lti import LtiPlant

from jitterloop.analysis.diagnose.simulation import Segment, predict_state


def _folded_record(x0, level, offset=None, n=300, seed=0):
    """A noise-free record of a second-order plant from ``x0``, folded at ``level`` (then offset)."""
    rng = np.random.default_rng(seed)
    plant = LtiPlant((1.0,), (1.0, 0.8, 1.0))
    h = 0.1
    u = np.repeat(rng.normal(size=n // 20 + 1), 20)[:n]
    seg0 = Segment(plant, h, u, np.zeros(n))
    r = sampled_response(plant, h, u, (), u_init=float(u[0]), O=seg0.free(plant))
    effects = (AbsoluteOutput(level),) + ((SensorOffset(offset),) if offset is not None else ())
    y = r.y_forced + r.O @ np.asarray(x0, float)
    for e in effects:
        y = e.map_output(y)
    return plant, h, u, y, effects


@pytest.mark.parametrize("x0, level", [((1.5, -0.7), 0.0), ((-2.0, 0.4), -0.3), ((0.2, 0.9), 0.5)])
def test_the_initial_state_is_found_through_the_fold(x0, level):
    plant, h, u, y, effects = _folded_record(x0, level)
    seg = Segment(plant, h, u, y, extra=effects)
    y_hat, x_hat = predict_state(seg)
    assert np.allclose(y_hat, y, atol=1e-7)
    # the fold is blind to the sign only where the whole run is mirrored; a record that crosses the fold pins x0
    assert np.allclose(x_hat, x0, atol=1e-6)


def test_a_fold_then_an_offset_is_fitted_through_both_maps():
    plant, h, u, y, effects = _folded_record((1.0, -0.5), 0.0, offset=0.25)
    seg = Segment(plant, h, u, y, extra=effects)
    y_hat, x_hat = predict_state(seg)
    assert np.allclose(y_hat, y, atol=1e-6) and np.allclose(x_hat, (1.0, -0.5), atol=1e-5)
