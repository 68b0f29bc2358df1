"""Tests of plant/lti.py: presets, the realisation, python-control input, errors."""

import control
import numpy as np
import pytest

from jitterloop.plant.lti import PRESETS, LtiPlant, PlantPreset, plant_from_tf, preset


def _tf_of(plant: LtiPlant, s: complex) -> complex:
    """C (sI - A)^-1 B at a complex point."""
    n = plant.order
    return complex((plant.C @ np.linalg.solve(s * np.eye(n) - plant.A, plant.B))[0, 0])


def _poly_ratio(num, den, s: complex) -> complex:
    return complex(np.polyval(num, s) / np.polyval(den, s))


POINTS = (0.3 + 0.7j, -2.0 + 1.0j, 1.5 - 0.2j, 4j)


# -- presets -------------------------------------------------------------------


def test_presets_are_the_papers_plants():
    first, second = preset("first"), preset("second")
    assert isinstance(first, PlantPreset) and set(PRESETS) == {"first", "second"}
    # eq. (1): 0.05 / (s + 0.05), h = 2.8 s, ref delay 8.2 ms
    assert first.plant.num == (0.05,) and first.plant.den == (1.0, 0.05)
    assert (first.h, first.ref_delay, first.ise_window) == (2.8, 8.2e-3, (70.0, 224.0))
    # eq. (2): 1.5 / (s^2 + 0.5 s + 1.5), h = 0.33 s, ref delay 0.76 ms
    assert second.plant.num == (1.5,) and second.plant.den == (1.0, 0.5, 1.5)
    assert (second.h, second.ref_delay, second.ise_window) == (0.33, 0.76e-3, (9.9, 26.4))
    assert first.plant.order == 1 and second.plant.order == 2
    assert first.plant.dc_gain == pytest.approx(1.0) and second.plant.dc_gain == pytest.approx(1.0)


def test_unknown_preset_lists_the_valid_names():
    with pytest.raises(ValueError, match=r"unknown plant 'third'.*first, second"):
        preset("third")


# -- realisation ----------------------------------------------------------------


@pytest.mark.parametrize(
    "num, den",
    [
        ([0.05], [1, 0.05]),
        ([1.5], [1, 0.5, 1.5]),
        ([2.0, -1.0, 3.0], [2.0, 1.0, 4.0, 0.5]),  # non-monic, with zeros
        ([1.0], [1.0, 0.0, 0.0]),  # double integrator
    ],
)
def test_realisation_matches_the_transfer_function(num, den):
    p = plant_from_tf(num, den)
    for s in POINTS:
        assert _tf_of(p, s) == pytest.approx(_poly_ratio(num, den, s), rel=1e-12)
    # y = x[0]: eq. (7) for a first-order plant, observable form in general
    assert p.C.tolist() == [[1.0] + [0.0] * (p.order - 1)]
    assert p.den[0] == 1.0  # stored monic


def test_matrices_are_read_only():
    p = preset("second").plant
    for m in (p.A, p.B, p.C):
        with pytest.raises(ValueError):
            m[0, 0] = 7.0


def test_leading_zeros_are_stripped():
    p = plant_from_tf([0.0, 0.0, 3.0], [0.0, 2.0, 1.0])
    assert p.num == (1.5,) and p.den == (1.0, 0.5)


def test_dc_gain_of_an_integrator_is_infinite():
    assert plant_from_tf([2.0], [1.0, 0.0]).dc_gain == float("inf")
    assert plant_from_tf([2.0], [4.0, 1.0]).dc_gain == pytest.approx(2.0)


def test_equal_transfer_functions_give_equal_plants():
    assert plant_from_tf([0.1], [2.0, 0.1]) == preset("first").plant
    assert hash(plant_from_tf([0.1], [2.0, 0.1])) == hash(preset("first").plant)


# -- strictly proper ------------------------------------------------------------


@pytest.mark.parametrize(
    "num, den",
    [([1.0, 1.0], [1.0, 2.0]), ([1.0, 0.0, 0.0], [1.0, 1.0, 1.0]), ([1.0, 2.0, 3.0], [1.0, 1.0])],
)
def test_not_strictly_proper_is_rejected(num, den):
    with pytest.raises(ValueError, match="strictly proper"):
        plant_from_tf(num, den)


@pytest.mark.parametrize(
    "num, den, what",
    [
        ([1.0], [3.0], "degree >= 1"),
        ([0.0, 0.0], [1.0, 1.0], "non-zero"),
        ([1.0], [0.0, 0.0], "non-zero"),
        ([np.nan], [1.0, 1.0], "finite"),
        ([1.0], [1.0, np.inf], "finite"),
        ([], [1.0, 1.0], "finite"),
    ],
)
def test_bad_polynomials_raise_with_a_reason(num, den, what):
    with pytest.raises(ValueError, match=what):
        plant_from_tf(num, den)


# -- python-control -------------------------------------------------------------


def test_control_transfer_function_is_accepted():
    p = plant_from_tf(control.tf([2.0], [2.0, 1.0, 3.0]))
    assert p.num == (1.0,) and p.den == (1.0, 0.5, 1.5)


def test_control_state_space_is_accepted():
    rng = np.random.default_rng(3)
    sys = control.ss(rng.normal(size=(3, 3)), rng.normal(size=(3, 1)), rng.normal(size=(1, 3)), 0.0)
    p = plant_from_tf(sys)
    assert p.order == 3
    for s in POINTS:
        assert _tf_of(p, s) == pytest.approx(complex(sys(s)), rel=1e-9)


def test_round_trip_through_control():
    p = preset("second").plant
    assert plant_from_tf(p.to_control()) == p


@pytest.mark.parametrize(
    "system, what",
    [
        (control.tf([1.0], [1.0, 0.5], 0.1), "continuous-time"),
        (control.tf([[[1.0], [1.0]]], [[[1.0, 1.0], [1.0, 2.0]]]), "SISO"),
        (control.ss([[-1.0]], [[1.0]], [[1.0]], [[2.0]]), "strictly proper"),
        ("not a system", "python-control system"),
    ],
)
def test_bad_control_objects_raise(system, what):
    with pytest.raises(ValueError, match=what):
        plant_from_tf(system)
