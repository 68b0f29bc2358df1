"""The diagnosis effects: one module per effect, each registering its hooks.

Every module subclasses :class:`~jitterloop.analysis.diagnose.effects.base.DiagnosisEffect`
(fit, prediction, complexity, evidence, words, generator parameters) and
registers it in :data:`REGISTRY`; the import order below is the order in
which candidates are tried and tie-broken (the vocabulary's order).
"""

from jitterloop.analysis.diagnose.effects.base import (
    REGISTRY,
    DiagnosisEffect,
    EvidenceContext,
    Fitted,
    Ranges,
    register,
    registered,
)
from jitterloop.analysis.diagnose.effects import variable_delay as _variable_delay  # noqa: F401
from jitterloop.analysis.diagnose.effects import dead_time as _dead_time  # noqa: F401
from jitterloop.analysis.diagnose.effects import saturation as _saturation  # noqa: F401
from jitterloop.analysis.diagnose.effects import dead_zone as _dead_zone  # noqa: F401
from jitterloop.analysis.diagnose.effects import backlash as _backlash  # noqa: F401
from jitterloop.analysis.diagnose.effects import coulomb_friction as _coulomb_friction  # noqa: F401
from jitterloop.analysis.diagnose.effects import quantization as _quantization  # noqa: F401
from jitterloop.analysis.diagnose.effects import actuator_lag as _actuator_lag  # noqa: F401
from jitterloop.analysis.diagnose.effects import gain_mismatch as _gain_mismatch  # noqa: F401
from jitterloop.analysis.diagnose.effects import sensor_offset as _sensor_offset  # noqa: F401
from jitterloop.analysis.diagnose.effects import packet_loss as _packet_loss  # noqa: F401
from jitterloop.analysis.diagnose.effects import output_saturation as _output_saturation  # noqa: F401
from jitterloop.analysis.diagnose.effects import output_nonlinearity as _output_nonlinearity  # noqa: F401
from jitterloop.analysis.diagnose.effects import input_offset as _input_offset  # noqa: F401
from jitterloop.analysis.diagnose.effects import asymmetric_friction as _asymmetric_friction  # noqa: F401
from jitterloop.analysis.diagnose.effects import state_nonlinearity as _state_nonlinearity  # noqa: F401
from jitterloop.analysis.diagnose.effects import absolute_output as _absolute_output  # noqa: F401

__all__ = ["REGISTRY", "DiagnosisEffect", "EvidenceContext", "Fitted", "Ranges", "register", "registered"]
