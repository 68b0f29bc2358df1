"""The deadline buffer (Luck and Ray 1990): a constant delay, which model 2 identifies exactly."""

import numpy as np

from jitterloop.analysis.convergence import theory_params
from jitterloop.plant.delays import delay_profile
from jitterloop.services.loop.scenario import Scenario
from jitterloop.services.studies.compensation import compare, format_table
from jitterloop.services.studies.experiment import run_inproc


def test_the_buffer_makes_the_delay_constant_and_model_2_finds_it():
    sc = Scenario("second", "rd75", 2, 5, compensation="buffer", n_samples=200, half_period=40)
    deadline = sc.actuator_deadline()
    assert deadline == sc.profile().bounds[1]
    log = run_inproc(sc)
    assert np.allclose(log.tau, deadline, rtol=0, atol=1e-12)
    # the theory of model 2 at a constant delay: the exact sampled plant with Gamma0(D), Gamma1(D)
    th = theory_params(sc.preset.plant, sc.period, 2, delay_profile("ref", sc.period, deadline))
    assert np.allclose(log.theta[-1], [th[n] for n in log.names], atol=2e-3)
    # without the buffer the same seed's delays vary
    assert np.ptp(run_inproc(Scenario("second", "rd75", 2, 5, n_samples=200)).tau) > 0.1 * sc.period


def test_compare_gives_a_table_of_every_variant():
    res = compare(seeds=range(2), plants=("second",), delays=("ref", "gam"))
    table = format_table(res)
    assert "buffer + model 2" in table and table.count("\n| ") >= 2
    # at the reference delay the buffer holds nothing back: the same ISE as model 2
    assert res[("second", "ref", "buffer + model 2")]["ise"] == res[("second", "ref", "model 2")]["ise"]
