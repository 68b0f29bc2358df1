"""The candidate library: one fitter per effect of the vocabulary.

Each candidate's parameters minimise the free-run *simulation* error on the
estimation segment (least squares on ``y - yhat``, ``x0`` re-fitted for every
trial), by closed-form least squares where the model is linear in them
(gain, offset), otherwise by a grid search followed by a bounded Brent /
trust-region refinement from the best grid point (the grid guards against
the local minima of delays and play). Three candidates are estimated from
structure the simulation error cannot see:

- ``quantization``: eligible only when the measured values lie on a
  lattice; its step is the lattice step (:func:`residual.lattice_step`).
- ``packet_loss``: which commands were lost is latent; EM alternates a
  mean-field posterior of every command's loss (:func:`loss_posteriors`, the
  pulse each loss leaves in the next outputs against white noise) with the
  rate that maximises the marginal likelihood of that evidence
  (:func:`loss_rate_ml`), counting only commands whose loss would change
  the applied input; the prediction on other data uses the posterior-mean
  applied input.
- ``variable_delay``: its mean model is model 2's fractional dead-time
  ``tau_mean < h`` (eq. 8-11), fitted like a dead time; what tells it from a
  constant dead time is the heteroscedasticity test (see
  :mod:`jitterloop.analysis.diagnose.select`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares, minimize_scalar
from scipy.signal import lfilter

from jitterloop.plant.discretize import delayed_arx_polynomials, discretize
from jitterloop.plant.effects import (
    ActuatorLag,
    Backlash,
    CoulombFriction,
    DeadTime,
    DeadZone,
    EffectError,
    GainMismatch,
    OutputSaturation,
    PacketLoss,
    Quantization,
    Saturation,
    SensorOffset,
    StaticOutputNonlinearity,
    VariableDelay,
    sampled_response,
)

from jitterloop.analysis.diagnose.residual import lattice_step
from jitterloop.analysis.diagnose.simulation import Segment, predict

__all__ = ["Fitted", "CANDIDATES", "fit_candidate", "predict_candidate", "decode_losses", "loss_posteriors",
           "loss_rate_ml", "LossPosterior", "refit_loss_rate"]


@dataclass(frozen=True)
class Fitted:
    """A fitted candidate.

    Attributes
    ----------
    effect : str
        Vocabulary name.
    parameters : dict
        Its parameters (vocabulary names).
    effects : tuple
        The effect objects to add to the nominal model for simulation.
    n_params : int
        Free parameters (for the selection penalty).
    extra : dict
        Candidate-specific state (noise level of the loss decoder...).
    """

    effect: str
    parameters: dict
    effects: tuple
    n_params: int
    extra: dict = field(default_factory=dict)


def _sse(seg: Segment, effects, lost=None) -> float:
    try:
        r = seg.y - predict(seg, effects, lost=lost)
    except (EffectError, np.linalg.LinAlgError):
        return float("inf")
    v = float(r @ r)
    return v if np.isfinite(v) else float("inf")


def _scalar(seg: Segment, make, grid) -> float:
    """Grid, then bounded Brent between the best point's neighbours."""
    grid = np.asarray(grid, float)
    costs = np.array([_sse(seg, make(g)) for g in grid])
    i = int(np.argmin(costs))
    lo = grid[max(i - 1, 0)]
    hi = grid[min(i + 1, grid.size - 1)]
    if hi <= lo:
        return float(grid[i])
    res = minimize_scalar(lambda v: _sse(seg, make(v)), bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-6 * max(abs(hi), 1e-12)})
    return float(res.x) if res.fun <= costs[i] else float(grid[i])


def _u_scale(seg: Segment) -> float:
    return float(np.max(np.abs(seg.u))) or 1.0


# -- the candidates ------------------------------------------------------------------------


def _fit_gain(seg: Segment) -> Fitted:
    base = seg.base_effects()
    r = sampled_response(seg.plant, seg.h, seg.u, base, u_init=float(seg.u[0]), O=seg.free(seg.plant))
    M = np.column_stack([r.y_forced, r.O])
    coef, *_ = np.linalg.lstsq(M, seg.y, rcond=None)
    g = float(coef[0]) if abs(coef[0]) > 1e-9 else 1e-9
    return Fitted("gain_mismatch", {"gain_ratio": g}, (GainMismatch(g),), 1)


def _fit_offset(seg: Segment) -> Fitted:
    base = seg.base_effects()
    r = sampled_response(seg.plant, seg.h, seg.u, base, u_init=float(seg.u[0]), O=seg.free(seg.plant))
    M = np.column_stack([np.ones(seg.n), r.O])
    coef, *_ = np.linalg.lstsq(M, seg.y - r.y_forced, rcond=None)
    c = float(coef[0])
    return Fitted("sensor_offset", {"offset": c}, (SensorOffset(c),), 1)


def _fit_dead_time(seg: Segment) -> Fitted:
    h = seg.h
    grid = h * np.concatenate([np.arange(0, 1, 1 / 8), np.arange(1, 6.01, 1 / 4)])
    d = _scalar(seg, lambda v: (DeadTime(max(v, 0.0)),), grid)
    return Fitted("dead_time", {"delay": d}, (DeadTime(d),), 1)


def _fit_variable_delay(seg: Segment) -> Fitted:
    h = seg.h
    grid = h * np.arange(0, 1, 1 / 16)
    tau = min(_scalar(seg, lambda v: (DeadTime(max(v, 0.0)),), grid), np.nextafter(h, 0))
    return Fitted("variable_delay", {"tau_mean": tau}, (VariableDelay(tau).mean_model(),), 1)


def _fit_saturation(seg: Segment) -> Fitted:
    u = seg.u
    qs_hi = np.quantile(u, [0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 0.98, 1.0])
    qs_lo = np.quantile(u, [0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5])
    best = (float("inf"), float(u.min()), float(u.max()))
    span = float(u.max() - u.min()) or 1.0
    for hi in qs_hi:
        for lo in qs_lo:
            if hi - lo <= 1e-3 * span:
                continue
            c = _sse(seg, (Saturation(lo, hi),))
            if c < best[0]:
                best = (c, float(lo), float(hi))
    _, lo0, hi0 = best

    def res(p):
        lo, hi = p
        if hi <= lo:
            return np.full(seg.n, 1e6)
        return seg.y - predict(seg, (Saturation(lo, hi),))

    try:
        out = least_squares(res, [lo0, hi0], bounds=([u.min() - span, u.min()], [u.max(), u.max() + span]),
                            x_scale=span, diff_step=1e-3)
        lo, hi = (float(v) for v in out.x)
        if not (hi > lo and 0.5 * out.fun @ out.fun * 2 <= best[0] + 1e-12):
            lo, hi = lo0, hi0
    except ValueError:
        lo, hi = lo0, hi0
    return Fitted("saturation", {"u_min": lo, "u_max": hi}, (Saturation(lo, hi),), 2)


def _fit_dead_zone(seg: Segment) -> Fitted:
    s = _u_scale(seg)
    w = _scalar(seg, lambda v: (DeadZone(max(v, 0.0)),), s * np.linspace(0, 0.9, 19))
    return Fitted("dead_zone", {"width": w}, (DeadZone(w),), 1)


def _fit_backlash(seg: Segment) -> Fitted:
    span = float(np.ptp(seg.u)) or 1.0
    w = _scalar(seg, lambda v: (Backlash(max(v, 0.0)),), span * np.linspace(0, 0.8, 17))
    return Fitted("backlash", {"width": w}, (Backlash(w),), 1)


def _fit_lag(seg: Segment) -> Fitted:
    h = seg.h
    grid = h * np.geomspace(0.05, 50, 25)
    T = _scalar(seg, lambda v: (ActuatorLag(max(v, 1e-6 * h)),), grid)
    return Fitted("actuator_lag", {"time_constant": T}, (ActuatorLag(T),), 1)


def _friction_ok(seg: Segment) -> bool:
    try:
        CoulombFriction(0.1).velocity_row(seg.plant)
        return True
    except EffectError:
        return False


def _fit_friction(seg: Segment) -> Fitted:
    s = _u_scale(seg)
    fc = _scalar(seg, lambda v: (CoulombFriction(max(v, 0.0)),), s * np.linspace(0, 0.9, 10))
    return Fitted("coulomb_friction", {"fc": fc}, (CoulombFriction(fc),), 1)


def _fit_quantization(seg: Segment) -> Fitted | None:
    q = lattice_step(seg.y)
    if q is None:
        return None
    return Fitted("quantization", {"step": q}, (Quantization(q),), 1)


def _fit_output_saturation(seg: Segment) -> Fitted | None:
    y = seg.y
    span = float(np.ptp(y)) or 1.0
    tol = 1e-9 * span + 1e-12
    at_max = np.sum(y >= y.max() - tol)
    at_min = np.sum(y <= y.min() + tol)
    need = max(3, int(0.01 * y.size))
    hi = float(y.max()) if at_max >= need else float("inf")
    lo = float(y.min()) if at_min >= need else float("-inf")
    if not (np.isfinite(hi) or np.isfinite(lo)):
        return None
    return Fitted("output_saturation", {"y_min": lo, "y_max": hi}, (OutputSaturation(lo, hi),),
                  int(np.isfinite(hi)) + int(np.isfinite(lo)))


def _fit_output_curve(seg: Segment) -> Fitted:
    y_ref = float(np.mean(seg.y))
    span = float(np.ptp(seg.y)) or 1.0
    c2 = _scalar(seg, lambda v: (StaticOutputNonlinearity(v, y_ref),), np.linspace(-2, 2, 21) / span)
    return Fitted("static_output_nonlinearity", {"c2": c2, "y_ref": y_ref},
                  (StaticOutputNonlinearity(c2, y_ref),), 1)


# -- packet loss: latent losses --------------------------------------------------------------


def _pulse_response(seg: Segment, n: int) -> tuple[np.ndarray, int]:
    """Output response to a one-sample unit pulse on the applied input, and whole-sample delay."""
    disc = discretize(seg.plant, seg.h, seg.input_delay)
    d = disc.whole_samples
    frac = discretize(seg.plant, seg.h, seg.input_delay - d * seg.h) if d else disc
    a, b = delayed_arx_polynomials(frac, seg.plant.C)
    imp = np.zeros(n)
    imp[0] = 1.0
    g = lfilter(b, a, imp)
    keep = np.flatnonzero(np.abs(g) > 1e-6 * (np.max(np.abs(g)) or 1.0))
    L = int(keep[-1]) + 1 if keep.size else 1
    return g[: max(L, 2)], d


@dataclass(frozen=True)
class LossPosterior:
    """Per-command posterior of the latent losses (:func:`loss_posteriors`).

    Attributes
    ----------
    q : ndarray
        Posterior probability that command ``k`` was lost.
    delta : ndarray
        Change of the applied input a loss of ``k`` would make,
        ``E[u_applied(k-1)] - u(k)``; zero where a loss is unobservable.
    log_lr : ndarray
        Log likelihood ratio ``ln p(y | lost_k) / p(y | received_k)`` of the
        local evidence (zero where unobservable).
    applied : ndarray
        The expected applied input ``u + E[e]``.
    sigma2 : float
        Noise variance re-estimated with the posterior (variational M-step).
    """

    q: np.ndarray
    delta: np.ndarray
    log_lr: np.ndarray
    applied: np.ndarray
    sigma2: float

    @property
    def observable(self) -> np.ndarray:
        return self.delta != 0.0


def _loss_sweep(u, g, d, r, m, q, prior_logit, sigma2) -> tuple[np.ndarray, np.ndarray]:
    """One forward coordinate-ascent sweep of the mean-field posterior, in place.

    The output error of the losses is ``sum_k e_k g(. - k - d)`` with
    ``e_k = u_applied(k) - u(k) = L_k (e_{k-1} - du_k)`` (``L_k`` the loss
    flag). ``r`` holds the residual with the expected contributions
    ``m_k = E[e_k]`` removed; for each command the own contribution is put
    back, the local log likelihood ratio of a loss (pulse ``delta g`` in
    white noise) is ``(2 delta r.g - delta^2 g.g) / (2 sigma^2)``, and
    ``q_k`` is its posterior. Sweeping forward lets ``delta_k`` see the
    updated ``m_{k-1}``, so a run of losses holds the value received before
    it.
    """
    n = u.size
    L = g.size
    du = np.diff(u, prepend=u[0])
    delta = np.zeros(n)
    log_lr = np.zeros(n)
    prior = 1.0 / (1.0 + np.exp(-prior_logit))
    for k in range(n):
        a = k + d
        rk = r[a: a + L]
        gk = g[: rk.size]
        if m[k] != 0.0:
            rk += m[k] * gk
        dk = (m[k - 1] if k else 0.0) - du[k]
        if dk != 0.0:
            lam = (2.0 * dk * (rk @ gk) - dk * dk * (gk @ gk)) / (2.0 * sigma2)
            log_lr[k] = lam
            q[k] = 1.0 / (1.0 + np.exp(-np.clip(prior_logit + lam, -60.0, 60.0)))
        else:
            q[k] = prior
        delta[k] = dk
        m[k] = q[k] * dk
        if m[k] != 0.0:
            rk -= m[k] * gk
    return delta, log_lr


#: Noise-variance multipliers of the sweeps (deterministic annealing): at high signal-to-noise the first
#: sweeps would otherwise commit to a loss one command early (the shifted pulse of a slow plant matches
#: almost as well) and coordinate ascent would stay in that local optimum.
_ANNEAL = (16.0, 8.0, 4.0, 2.0, 1.0, 1.0)


def loss_posteriors(seg: Segment, p: float, sigma2: float, sweeps: int = 6) -> LossPosterior:
    """Mean-field posterior of which commands were lost, at loss rate ``p``.

    Why mean-field: the exact posterior over ``2^n`` loss patterns is out of
    reach (a loss shifts the output for the whole pulse response), but each
    loss leaves a known pulse ``delta_k g``, so coordinate ascent on
    independent per-command posteriors (a sparse binary deconvolution) is
    cheap and, unlike a hard greedy decision, keeps the weak evidence of
    losses below the noise, which the rate estimate needs.

    Parameters
    ----------
    seg : Segment
    p : float
        Prior loss probability.
    sigma2 : float
        White measurement-noise variance.
    sweeps : int
        Forward sweeps from ``q = 0``, the first at ``16 sigma^2`` then
        halving to ``sigma^2`` (:data:`_ANNEAL`).
    """
    g, d = _pulse_response(seg, min(seg.n, 4000))
    n, L = seg.n, g.size
    r = np.concatenate([seg.y - predict(seg), np.zeros(L + d + 2)])
    m = np.zeros(n)
    q = np.zeros(n)
    prior_logit = float(np.log(p / (1.0 - p)))
    delta = log_lr = np.zeros(n)
    for temperature in _ANNEAL[-sweeps:] if sweeps <= len(_ANNEAL) else (1.0,) * (sweeps - len(_ANNEAL)) + _ANNEAL:
        delta, log_lr = _loss_sweep(seg.u, g, d, r, m, q, prior_logit, temperature * sigma2)
    # variational M-step for the noise: E||y - yhat||^2 = ||r||^2 + sum Var(e_k) ||g||^2
    s2 = float((r[:n] @ r[:n] + np.sum(q * (1.0 - q) * delta * delta) * (g @ g)) / n)
    return LossPosterior(q, delta, log_lr, seg.u + m, max(s2, 1e-12 * float(np.var(seg.y)) + 1e-300))


def loss_rate_ml(log_lr, observable, lo: float = 1e-4, hi: float = 0.9) -> float:
    """The loss rate maximising ``sum_k ln(1 - p + p exp(log_lr_k))`` over observable commands.

    Why: with the local evidence of each command summarised by its likelihood
    ratio, this is the marginal likelihood of ``p`` (each command lost with
    probability ``p``). A command whose loss would change nothing carries no
    information and is left out, and a loss hidden in the noise is counted
    with the probability the noise lets it have, so neither the undetectable
    losses nor the detection probability bias the rate (the greedy count of
    clear detections did both). The function is concave in ``p``: bounded
    Brent finds its maximum.
    """
    lam = np.clip(np.asarray(log_lr, float)[np.asarray(observable, bool)], -60.0, 60.0)
    if lam.size == 0:
        return lo
    ratio = np.exp(lam) - 1.0
    res = minimize_scalar(lambda p: -float(np.sum(np.log1p(p * ratio))), bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-7})
    return float(res.x)


def decode_losses(seg: Segment, p: float, sigma2: float) -> np.ndarray:
    """Maximum-posterior loss flags (``q > 1/2``) of :func:`loss_posteriors`."""
    return loss_posteriors(seg, p, sigma2).q > 0.5


def _fit_packet_loss(seg: Segment, iterations: int = 8, p0: float = 0.05, sigma2_0: float | None = None) -> Fitted:
    """Loss rate by EM: posteriors at the current ``(p, sigma^2)``, then their maximum likelihood.

    ``sigma^2`` starts from ``sigma2_0``, by default from the first
    differences of the nominal residual (insensitive to the slow part of any
    mismatch), ``p`` from ``p0`` (5 %; :func:`refit_loss_rate` starts from the
    estimation-half fit).
    """
    if sigma2_0 is None:
        r0 = seg.y - predict(seg)
        sigma2 = float(np.var(np.diff(r0)) / 2.0) or 1e-12
    else:
        sigma2 = float(sigma2_0)
    p = float(p0)
    post = None
    for _ in range(iterations):
        post = loss_posteriors(seg, p, sigma2)
        p_new = loss_rate_ml(post.log_lr, post.observable)
        sigma2 = post.sigma2
        converged = abs(p_new - p) <= 1e-4 * max(p, 1e-3)
        p = p_new
        if converged:
            break
    lost = post.q > 0.5
    return Fitted("packet_loss", {"loss_rate": p}, (PacketLoss(p),), 1,
                  {"sigma2": sigma2, "lost": int(lost.sum())})


def refit_loss_rate(fitted: Fitted, seg: Segment) -> Fitted:
    """The packet-loss candidate re-estimated by the same EM on ``seg`` (the whole record).

    Why: selection needs data the fit did not see, so the candidate is
    fitted on the estimation half and judged on the other; but once it is
    chosen, the rate is a parameter like any other and is best estimated
    from all the data. The estimation half of an open-loop record has only
    110-180 commands whose loss would change the applied input, and the rate
    scatters with their few losses; the whole record doubles them. EM starts
    from the estimation-half ``(p, sigma^2)``.
    """
    return _fit_packet_loss(seg, p0=min(max(fitted.parameters["loss_rate"], 1e-3), 0.5),
                            sigma2_0=fitted.extra.get("sigma2"))


CANDIDATES = {
    "variable_delay": _fit_variable_delay,
    "dead_time": _fit_dead_time,
    "saturation": _fit_saturation,
    "dead_zone": _fit_dead_zone,
    "backlash": _fit_backlash,
    "coulomb_friction": _fit_friction,
    "quantization": _fit_quantization,
    "actuator_lag": _fit_lag,
    "gain_mismatch": _fit_gain,
    "sensor_offset": _fit_offset,
    "packet_loss": _fit_packet_loss,
    "output_saturation": _fit_output_saturation,
    "static_output_nonlinearity": _fit_output_curve,
}


def fit_candidate(name: str, seg: Segment) -> Fitted | None:
    """Fit candidate ``name`` on ``seg``; ``None`` when it does not apply to the data."""
    if name == "coulomb_friction" and not _friction_ok(seg):
        return None
    return CANDIDATES[name](seg)


def predict_candidate(fitted: Fitted, seg: Segment) -> tuple[np.ndarray, dict]:
    """Free-run prediction of a fitted candidate on another segment.

    Returns the prediction and per-segment facts (decoded losses).
    """
    if fitted.effect == "packet_loss":
        post = loss_posteriors(seg, fitted.parameters["loss_rate"], fitted.extra["sigma2"])
        # the posterior-mean applied input is the minimum mean-square prediction given the data; the
        # maximum-posterior mask would drop every loss below even odds, i.e. most small closed-loop ones
        soft = Segment(seg.plant, seg.h, post.applied, seg.y, seg.input_delay, seg.t0)
        return predict(soft), {"lost": int(np.sum(post.q > 0.5))}
    return predict(seg, fitted.effects), {}
