"""jitterloop.plant.paper: the paper's constants live in one place and every default reads them."""

import inspect

import numpy as np

from jitterloop.analysis import sweep
from jitterloop.plant import paper, rls
from jitterloop.plant.delays import delay_profile
from jitterloop.services.loop.scenario import N_SAMPLES, Scenario
from jitterloop.services.nodes.controller import ControllerConfig, initial_guess, square_wave
from jitterloop.services.nodes.pole_placement import design_spec
from jitterloop.services.studies.sensitivity import VARIANTS


def test_the_paper_values():
    assert (paper.N_SAMPLES, paper.HALF_PERIOD, paper.FORGETTING_FACTOR) == (83, 30, 0.99)
    assert paper.FIRST_ORDER_DESIGN == {"pole": -0.2, "observer": -0.4}
    assert paper.SECOND_ORDER_DESIGN == {"w_m": 1.8, "zeta_m": 0.7, "w_o": 3.6, "zeta_o": 0.7}


def test_every_default_reads_them():
    cfg = ControllerConfig
    assert (cfg.lam, cfg.p0, cfg.u_limits, cfg.half_period, cfg.reference_amplitude) == (
        paper.FORGETTING_FACTOR, paper.P0, paper.U_LIMITS, paper.HALF_PERIOD, paper.REFERENCE_AMPLITUDE)
    assert N_SAMPLES == Scenario("first", "ref", 1).n_samples == paper.N_SAMPLES
    assert inspect.signature(rls.rls_update).parameters["lam"].default == paper.FORGETTING_FACTOR
    assert inspect.signature(square_wave).parameters["half_period"].default == paper.HALF_PERIOD
    assert inspect.signature(initial_guess).parameters["pole"].default == paper.INITIAL_POLE
    assert (sweep.PAPER_SAMPLES, sweep.PAPER_HALF_PERIOD) == (paper.N_SAMPLES, paper.HALF_PERIOD)
    base = VARIANTS[0]
    assert (base.lam, base.p0, base.half_period, base.guess_pole) == (
        paper.FORGETTING_FACTOR, paper.P0, paper.HALF_PERIOD, paper.INITIAL_POLE)
    gam = delay_profile("gam", 2.8, 8.2e-3)
    assert (gam.shape, gam.scale) == (paper.GAM_SHAPE, paper.GAM_SCALE)


def test_the_designs_are_the_section_2_2_poles_mapped_by_exp_sh():
    h = 2.8
    spec = design_spec("first", h)
    assert np.allclose(spec.Am, [1.0, -np.exp(-0.2 * h)]) and np.allclose(spec.Ao, [1.0, -np.exp(-0.4 * h)])
    h = 0.33
    spec = design_spec("second", h)
    wn, z = 1.8, 0.7
    roots = np.exp(h * np.array([complex(-z * wn, wn * np.sqrt(1 - z * z)), complex(-z * wn, -wn * np.sqrt(1 - z * z))]))
    assert np.allclose(spec.Am, np.real(np.poly(roots)))
