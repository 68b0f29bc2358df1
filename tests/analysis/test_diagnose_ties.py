"""A tie the data cannot break is said, not decided by rounding.

With every block's initial state fitted, a constant input offset of a stable
plant is a sensor offset of (static gain x offset) plus a free response: the
two candidates score the same to the last digits. The diagnosis names
``sensor_offset`` and says that ``input_offset`` fits identically.
"""

import pytest

from jitterloop.analysis.diagnose.cases import generate_case
from jitterloop.analysis.diagnose.core import diagnose


@pytest.mark.parametrize("effect", ["sensor_offset", "input_offset"])
def test_input_and_sensor_offset_tie_is_named_and_said(effect):
    c = generate_case(effect, "second", "open", 0)
    d = diagnose(c.data, c.model, candidates=("sensor_offset", "input_offset", "gain_mismatch", "dead_time"))
    scores = {x.effect: x.score for x in d.candidates}
    assert scores["sensor_offset"] == pytest.approx(scores["input_offset"], rel=1e-9)
    assert d.effect == "sensor_offset"
    assert "input_offset" in d.explanation and "fits identically" in d.explanation
    # the sensor offset that stands for an input offset is the input offset times the plant's static gain
    if effect == "input_offset":
        gain = float(c.model.plant.dc_gain)
        assert d.parameters["offset"] == pytest.approx(gain * c.parameters["offset"], rel=0.2)
