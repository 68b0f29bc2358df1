"""The registry of diagnosis effects (one module per effect)."""

import pytest

from jitterloop.plant.effects import EFFECTS

from jitterloop.analysis.diagnose.cases import CASE_EFFECTS, generate_case
from jitterloop.analysis.diagnose.core import DEFAULT_CANDIDATES
from jitterloop.analysis.diagnose.effects import REGISTRY, DiagnosisEffect, register, registered


def test_every_effect_of_the_vocabulary_has_its_hooks():
    assert set(REGISTRY) == set(EFFECTS)
    assert tuple(REGISTRY) == DEFAULT_CANDIDATES
    for name, hooks in REGISTRY.items():
        assert hooks.name == name and hooks.what, name
        assert type(hooks).fit is not DiagnosisEffect.fit, name


def test_generator_parameters_come_from_the_hooks():
    for name in CASE_EFFECTS[1:]:
        p = registered(name).case_parameters(0.5, 0.1, 1.0, 1.0, 1.0)
        assert set(p) == set(EFFECTS[name].param_names), name


def test_registry_rejects_a_duplicate_and_names_the_valid_ones():
    class Twice(DiagnosisEffect):
        name = "dead_zone"

    with pytest.raises(ValueError, match="twice"):
        register(Twice())
    with pytest.raises(ValueError, match="valid: variable_delay"):
        registered("no_such_effect")


def test_case_generator_is_unchanged_by_the_registry():
    c = generate_case("dead_zone", "motor", "open", 0)
    assert c.parameters == pytest.approx({"width": 0.12052641482596042})
