"""The packet-loss estimator against routes that do not share its approximations.

- the rate's marginal likelihood maximum against a brute-force grid;
- the mean-field posterior against exact enumeration of every loss pattern;
- on synthetic data where the lost commands are known, the estimated rate
  against the empirical rate of the losses a loss could be seen at all;
- no losses found in noise alone.
"""

import itertools

import numpy as np

from jitterloop.analysis.diagnose.candidates import fit_candidate, loss_posteriors, loss_rate_ml, predict_candidate, refit_loss_rate
from jitterloop.analysis.diagnose.effects.packet_loss import expected_applied
from jitterloop.analysis.diagnose.simulation import Segment, predict
from jitterloop.plant.effects import PacketLoss, hold_lost, sampled_response
from jitterloop.plant.lti import LtiPlant

MOTOR = LtiPlant((2.0,), (0.5, 1.0))
H = 0.05


def _lossy(u, lost, sigma, rng):
    """Measured output of the motor with the commands ``lost`` held, plus white noise."""
    y = sampled_response(MOTOR, H, u, [PacketLoss(0.5)], lost=lost, u_init=float(u[0])).y_forced
    return y + sigma * rng.normal(size=u.size)


def test_rate_maximises_the_marginal_likelihood_like_a_grid():
    rng = np.random.default_rng(0)
    log_lr = np.where(rng.random(400) < 0.1, rng.normal(4.0, 2.0, 400), rng.normal(-2.0, 1.5, 400))
    observable = rng.random(400) < 0.8
    grid = np.linspace(1e-4, 0.9, 90001)
    lam = log_lr[observable]
    ll = [np.sum(np.log(1 - p + p * np.exp(lam))) for p in grid[::100]]
    coarse = grid[::100][int(np.argmax(ll))]
    fine = grid[(grid > coarse - 0.002) & (grid < coarse + 0.002)]
    best = fine[int(np.argmax([np.sum(np.log(1 - p + p * np.exp(lam))) for p in fine]))]
    assert abs(loss_rate_ml(log_lr, observable) - best) < 1e-4
    assert loss_rate_ml(np.zeros(5), np.zeros(5, bool)) == 1e-4  # nothing observable: no evidence


def test_mean_field_posterior_matches_exact_enumeration():
    """Ten commands, three of them changes: every 2^10 loss pattern weighed exactly."""
    rng = np.random.default_rng(1)
    u = np.repeat([0.0, 1.5, -1.0, 0.5], [3, 3, 2, 2])
    lost_true = np.zeros(10, bool)
    lost_true[3] = True
    sigma, p = 0.02, 0.2
    y = _lossy(u, lost_true, sigma, rng)
    seg = Segment(MOTOR, H, u, y)
    logw, pats = [], []
    for bits in itertools.product([False, True], repeat=10):
        lost = np.array(bits)
        r = y - predict(seg, (PacketLoss(0.5),), lost=lost)
        logw.append(-(r @ r) / (2 * sigma**2) + lost.sum() * np.log(p) + (10 - lost.sum()) * np.log(1 - p))
        pats.append(lost)
    w = np.exp(np.array(logw) - max(logw))
    exact = (w[:, None] * np.array(pats)).sum(0) / w.sum()
    post = loss_posteriors(seg, p, sigma**2)
    assert not post.observable[:3].any()  # before the first change a loss changes nothing
    assert np.allclose(post.q, exact, atol=0.05), (post.q, exact)
    assert np.allclose(post.q[~post.observable], p)  # unobservable commands keep the prior
    assert np.array_equal(post.q > 0.5, exact > 0.5)


def _fit_against_truth(u, p_true, rng):
    """Lose commands at ``p_true``, fit: the fitted rate, the realised share of
    observable losses (a loss is observable when it changes the applied input)."""
    lost = rng.random(u.size) < p_true
    lost[0] = False
    y = _lossy(u, lost, 0.03, rng)
    f = fit_candidate("packet_loss", Segment(MOTOR, H, u, y))
    applied = hold_lost(u, lost, u[0])
    observable = np.concatenate([[False], applied[:-1] != u[1:]])
    return f.parameters["loss_rate"], lost[observable].mean(), observable


def test_rate_matches_the_empirical_rate_of_observable_losses():
    """Every command differs (closed-loop like); noise of about a loss pulse's size."""
    rng = np.random.default_rng(2)
    n = 1500
    u = rng.normal(0.0, 0.5, n)
    for p_true, tol in ((0.05, 0.2), (0.1, 0.2), (0.3, 0.4)):
        rate, empirical, _ = _fit_against_truth(u, p_true, rng)
        # at 30 % the runs of losses make the mean-field under-estimate (documented): a wider band there
        assert abs(rate - empirical) <= tol * empirical, (p_true, rate, empirical)


def test_open_loop_holds_hide_losses_without_biasing_the_rate():
    """Steps held 5 samples: most losses change nothing; the rate is still the loss probability."""
    rng = np.random.default_rng(3)
    n = 3000
    u = np.repeat(rng.normal(0.0, 1.0, n // 5), 5)
    rate, empirical, observable = _fit_against_truth(u, 0.1, rng)
    assert observable.mean() < 0.3
    assert abs(rate - empirical) <= 0.2 * empirical, (rate, empirical)


def test_no_losses_in_noise_alone():
    rng = np.random.default_rng(4)
    u = rng.normal(0.0, 1.0, 1200)
    y = _lossy(u, np.zeros(1200, bool), 0.05, rng)
    f = fit_candidate("packet_loss", Segment(MOTOR, H, u, y))
    assert f.parameters["loss_rate"] < 0.01 and f.extra["lost"] <= 2


def test_rate_refitted_on_the_whole_record_matches_the_realised_share():
    """Open loop, steps held 4 samples, 12 % losses known: the EM rate on the whole record (what a chosen
    packet_loss reports) against the realised share of observable losses."""
    rng = np.random.default_rng(5)
    n = 1600
    u = np.repeat(rng.normal(0.0, 1.0, n // 4), 4)
    lost = rng.random(n) < 0.12
    lost[0] = False
    y = _lossy(u, lost, 0.02, rng)
    applied = hold_lost(u, lost, u[0])
    observable = np.concatenate([[False], applied[:-1] != u[1:]])
    whole = lost[observable].mean()
    half = n // 2
    est = fit_candidate("packet_loss", Segment(MOTOR, H, u[:half], y[:half]))
    f = refit_loss_rate(est, Segment(MOTOR, H, u, y))
    assert abs(f.parameters["loss_rate"] - whole) <= 0.1 * whole, (f.parameters, whole, est.parameters)


def test_held_out_prediction_decodes_nothing_from_the_outputs_it_is_judged_on():
    """Outputs changed by pulses (as lost commands would leave) change the packet-loss prediction only
    through the fitted initial state: no loss is decoded from the judged outputs."""
    rng = np.random.default_rng(6)
    n = 600
    u = np.repeat(rng.normal(0.0, 1.0, n // 4), 4)
    lost = rng.random(n) < 0.2
    y = _lossy(u, lost, 0.02, rng)
    f = fit_candidate("packet_loss", Segment(MOTOR, H, u, y))
    y2 = y + np.where(rng.random(n) < 0.05, 0.5, 0.0)
    a, _ = predict_candidate(f, Segment(MOTOR, H, u, y))
    b, _ = predict_candidate(f, Segment(MOTOR, H, u, y2))
    O = Segment(MOTOR, H, u, y).free(MOTOR)
    diff = b - a
    coef, *_ = np.linalg.lstsq(O, diff, rcond=None)
    assert np.max(np.abs(diff - O @ coef)) < 1e-9
    assert np.allclose(a, predict(Segment(MOTOR, H, expected_applied(u, f.parameters["loss_rate"]), y)))


def test_expected_applied_input_is_the_mean_over_drawn_losses():
    rng = np.random.default_rng(7)
    u = rng.normal(0.0, 1.0, 40)
    p = 0.3
    draws = np.array([hold_lost(u, rng.random(u.size) < p, u[0]) for _ in range(20000)])
    assert np.max(np.abs(draws.mean(axis=0) - expected_applied(u, p))) < 0.05
