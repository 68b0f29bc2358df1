"""``jitterloop cost``: the jump-linear expected cost of a scenario against a Monte Carlo of the same scenario.

The Monte Carlo is the whole loop (sensor, CAN bus with its delays, controller
node, actuator, event-driven plant, wire quantisation) run in process with
measurement noise and the controller frozen as an ``rst`` scenario: an
independent route to the numbers the jump-linear matrices give.
"""

from dataclasses import replace

import numpy as np
import pytest

from jitterloop.analysis.metrics import run_metrics
from jitterloop.services.cli.main import main
from jitterloop.services.studies.cost import frozen_controller, scenario_cost
from jitterloop.services.studies.experiment import run_inproc
from jitterloop.services.studies.scenarios import load_scenario

SIGMA = 0.05
BURN = 200


def _frozen_run(sc, ctrl, seed, n):
    frozen = replace(sc, controller="rst", rst=(tuple(ctrl.R), tuple(ctrl.S), tuple(ctrl.S)), reference=(0.0,),
                     noise_std=SIGMA, n_samples=n, seed=seed, poles=None, observer_poles=None)
    log = run_inproc(frozen)
    t0, t1 = BURN * sc.period, (n - 1) * sc.period
    m = run_metrics(log, frozen.preset, window=(t0, t1))
    return log.y[BURN:], log.u[BURN:], m.ise_continuous / (t1 - t0)


@pytest.mark.parametrize("name", ["dc-motor-pid", "servo"])
def test_expected_cost_matches_a_monte_carlo_of_the_scenario_within_10_percent(name):
    sc = load_scenario(name).scenario
    c = scenario_cost(sc, SIGMA)
    assert c.cost.mean_square_stable and 0 < c.cost.spectral_radius < 1
    ctrl, _ = frozen_controller(sc)
    runs = [_frozen_run(sc, ctrl, seed, 1800) for seed in range(2)]
    y = np.concatenate([r[0] for r in runs])
    u = np.concatenate([r[1] for r in runs])
    cont = np.mean([r[2] for r in runs])
    assert np.mean(y**2) == pytest.approx(c.cost.measured, rel=0.10)
    assert np.mean(u**2) == pytest.approx(c.cost.input, rel=0.10)
    assert cont == pytest.approx(c.cost.continuous, rel=0.10)


def test_an_unstable_frozen_loop_is_reported_as_not_mean_square_stable(capsys):
    sc = replace(load_scenario("dc-motor-pid").scenario, pid=(200.0, 40.0, 0.5, 0.05), delay="rd100")
    c = scenario_cost(sc)
    assert not c.cost.mean_square_stable and c.cost.spectral_radius >= 1
    assert "NO" in c.summary()


def test_cost_command_prints_json(capsys):
    assert main(["cost", "--scenario", "servo", "--json"]) == 0
    import json

    out = json.loads(capsys.readouterr().out)[0]
    assert out["mean_square_stable"] and out["sampled"] > 0 and out["continuous"] > 0
