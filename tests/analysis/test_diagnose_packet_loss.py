"""The packet-loss estimator against routes that do not share its approximations.

- the rate's marginal likelihood maximum against a brute-force grid;
- the mean-field posterior against exact enumeration of every loss pattern;
- on synthetic data where the lost commands are known, the estimated rate
  against the empirical rate of the losses a loss could be seen at all;
- no losses found in noise alone;
- the held-out evidence (losses integrated out at a rate fitted elsewhere)
  against the exact marginal likelihood over every loss pattern, and the
  held-out mean-shift check against Monte Carlo draws of the loss model;
- on data with an unmodelled extra pole, a cubic spring or Coulomb friction
  (no losses at all) the packet-loss candidate does not win.
"""

import doctest
import itertools

import numpy as np
import pytest
from scipy.special import logsumexp

from jitterloop.analysis.diagnose.candidates import fit_candidate, loss_posteriors, loss_rate_ml, predict_candidate, refit_loss_rate
from jitterloop.analysis.diagnose import NominalModel, dataset_from_arrays, diagnose
import jitterloop.analysis.diagnose.effects.packet_loss as packet_loss_hooks
from jitterloop.analysis.diagnose.effects.packet_loss import (
    MEAN_SHIFT_Z,
    expected_applied,
    expected_segment,
    held_out_evidence,
    mean_shift_z,
)
from jitterloop.analysis.diagnose.core import block_spans
from jitterloop.analysis.diagnose.effects import registered
from jitterloop.analysis.diagnose.simulation import Segment, join, predict
from jitterloop.plant.effects import CoulombFriction, PacketLoss, StateNonlinearity, hold_lost, sampled_response, simulate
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


def test_held_out_evidence_is_a_lower_bound_of_the_exact_marginal_likelihood():
    """Thirty quiet samples (no loss can show), then twelve random commands and a hold: the variational
    evidence at a given rate and noise against ln sum_L p(y | L) p(L) over every pattern of the thirteen
    commands a loss can change (the commands of the quiet lead-in change nothing and sum out)."""
    gaps = []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        lead, m, p, sigma = 30, 12, 0.15, 0.05
        n = lead + m + 10
        u = np.zeros(n)
        u[lead:lead + m] = rng.normal(0.0, 1.0, m)
        u[lead + m:] = u[lead + m - 1]
        lost = np.zeros(n, bool)
        lost[lead:lead + m] = rng.random(m) < p
        y = sampled_response(MOTOR, H, u, [PacketLoss(0.5)], lost=lost, u_init=0.0).y_forced
        y = y + sigma * rng.normal(size=n)
        seg = Segment(MOTOR, H, u, y)
        ev = held_out_evidence(seg, p, sigma**2)
        s2 = sigma**2
        bound = -0.5 * n * np.log(2 * np.pi * s2) - ev.expected_sse / (2 * s2) - ev.kl
        r = y - predict(seg)
        G = np.column_stack([sampled_response(MOTOR, H, np.eye(n)[k], u_init=0.0).y_forced for k in range(n)])
        terms = []
        for bits in itertools.product((False, True), repeat=m + 1):
            L = np.zeros(n, bool)
            L[lead:lead + m + 1] = bits
            res = r - G @ (hold_lost(u, L, 0.0) - u)
            k = int(L.sum())
            terms.append(-(res @ res) / (2 * s2) + k * np.log(p) + (m + 1 - k) * np.log(1 - p))
        exact = logsumexp(terms) - 0.5 * n * np.log(2 * np.pi * s2)
        assert bound <= exact + 1e-9, (seed, bound, exact)
        gaps.append(exact - bound)
    # tight where the mean field finds the losses (measured below 0.9 nat in 7 of 8; seed 5 stops in a local
    # optimum, 18.6 nats below: the bound then understates the evidence, never overstates it)
    assert np.median(gaps) < 0.5 and sum(g < 1.0 for g in gaps) >= 6, gaps
    # in the score's units: the likelihood-equivalent SSE reproduces the profiled log ratio
    assert np.isclose(0.5 * ev.n * np.log(ev.sse0 / ev.sse_equivalent), ev.log_ratio)


def _mean_shift_draws(p_true, p_model, sigma, seeds=range(200)):
    zs = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        n = 300
        u = np.repeat(rng.normal(0.0, 1.0, n // 5), 5)
        y = _lossy(u, rng.random(n) < p_true, sigma, rng)
        seg = Segment(MOTOR, H, u, y)
        y0 = predict(seg)
        zs.append(mean_shift_z(y - y0, predict(expected_segment(seg, p_model)) - y0))
    return np.array(zs)


def test_mean_shift_check_is_calibrated_under_the_loss_model_and_fails_without_losses():
    """Monte Carlo of the loss model itself: z about standard normal, rarely beyond the level (measured
    4.5 %, 0.5 % and 0 % at the three settings; the losses' own randomness is not Gaussian); without losses,
    a model that claims 30 % moves the mean prediction away from the data and is rejected."""
    for p, sigma, most in ((0.1, 0.05, 0.07), (0.3, 0.05, 0.03), (0.1, 0.3, 0.03)):
        z = _mean_shift_draws(p, p, sigma)
        assert abs(z.mean()) < 0.5 and 0.7 < z.std() < 1.3, (p, sigma, z.mean(), z.std())
        assert np.mean(z > MEAN_SHIFT_Z) <= most, (p, sigma, np.mean(z > MEAN_SHIFT_Z))
    assert np.mean(_mean_shift_draws(0.0, 0.3, 0.05, seeds=range(20)) > MEAN_SHIFT_Z) == 1.0


def _steps(n, hold, rng):
    change = rng.random(n) < 1.0 / hold
    change[0] = True
    return rng.normal(0.0, 1.0, int(change.sum()))[np.cumsum(change) - 1]


SECOND = LtiPlant((1.5,), (1.0, 0.5, 1.5))


def _unmodelled(kind, seed=0, n=1200):
    """Open-loop data with physics outside the nominal model and no losses; noise half the effect's RMS."""
    rng = np.random.default_rng([seed, 11])
    if kind == "extra_pole":  # a series pole, T = 0.25 s (in the vocabulary as an actuator lag)
        nominal, h, T = SECOND, 0.33, 0.25
        u = _steps(n, 4, rng)
        true = LtiPlant((1.5 / T,), tuple(np.polymul([1.0, 1.0 / T], SECOND.den)))
        y = simulate(true, h, u).y
    elif kind == "cubic_stiffness":
        nominal, h = SECOND, 0.33
        u = 1.5 * _steps(n, 4, rng)
        y_lin = simulate(nominal, h, u).y
        y = simulate(nominal, h, u, [StateNonlinearity(0.6 * np.std(u) / (2 * np.std(y_lin)) ** 3)]).y
    else:  # Coulomb friction of a quarter of the input's spread on the motor
        nominal, h = MOTOR, H
        u = _steps(n, 5, rng)
        y = simulate(nominal, h, u, [CoulombFriction(0.25 * np.std(u))]).y
    contribution = np.sqrt(np.mean((y - simulate(nominal, h, u).y) ** 2))
    y = y + 0.5 * contribution * rng.normal(size=n)
    return dataset_from_arrays(h * np.arange(n), u, y, None, source=kind), NominalModel(nominal)


@pytest.mark.parametrize("kind, rivals", [
    ("extra_pole", ("actuator_lag", "dead_time", "variable_delay")),
    ("cubic_stiffness", ("state_nonlinearity", "gain_mismatch", "saturation")),
    ("coulomb_friction", ("coulomb_friction", "dead_zone", "gain_mismatch")),
])
def test_packet_loss_does_not_win_on_unmodelled_dynamics(kind, rivals):
    """Issue 11: judged by its held-out likelihood, a loss model may not absorb dynamics it does not model.
    The rivals are the candidates that describe (or, for the gain, approximate) the true physics; the whole
    vocabulary takes minutes per case here (measured with it: actuator_lag 463 over dead_time 437 over
    packet_loss 201 on the extra pole, docs/diagnosis.md)."""
    data, model = _unmodelled(kind)
    d = diagnose(data, model, candidates=("packet_loss",) + rivals)
    assert d.mismatch and d.effect != "packet_loss", [(c.effect, c.score, c.note) for c in d.candidates]
    if kind != "extra_pole":
        # alone it says none: under the AR(1) noise fitted with the losses its held-out evidence stays below the
        # 5 % floor (measured score 0.2 and -3.7), and holding commands at random cannot bend the mean output
        # the way a spring or friction does, so the held-out mean-shift check rules it out as well
        alone = diagnose(data, model, candidates=("packet_loss",))
        assert alone.effect == "none", [(c.effect, c.score, c.note) for c in alone.candidates]
        blocks = [Segment(model.plant, data.h, data.u[a:b], data.y[a:b], model.input_delay, float(data.t[a]))
                  for a, b in block_spans(len(data))]
        folds = [join(blocks[i::2]) for i in range(2)]
        facts = [predict_candidate(fit_candidate("packet_loss", folds[1 - i]), folds[i])[1] for i in range(2)]
        assert "contradicts the loss model" in registered("packet_loss").held_out_check(facts), facts


def test_doctests():
    """expected_applied, mean_shift_z and contiguous (blocks that tile the record run as one, a gap does not)."""
    assert doctest.testmod(packet_loss_hooks).failed == 0
