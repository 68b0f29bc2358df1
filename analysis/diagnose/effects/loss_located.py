"""Where the commands were lost, for ``located`` of a chosen ``packet_loss``.

The mean-field posterior (:func:`.packet_loss.loss_posteriors`) treats the
commands as independent and a run of losses through its expected held
value, which is what the rate estimate needs; as a report of *where* the
losses were its hard decisions miss some: on generated closed-loop cases a
decoder told the true plant, noise and every other command's fate found
0.83-0.91 of the visible losses, the mean-field MAP decisions 0.70-0.83.
Two steps close most of that gap:

- :func:`refine_losses` moves from the MAP pattern by exact single-command
  flips (iterated conditional modes) on the exact hold model: a flip of
  command ``k`` changes the applied input over ``k`` and the losses after
  it that hold its value, and is kept when it raises the log posterior.
- :func:`likely_windows` adds, in every stretch of ``2 m + 1`` commands
  where a loss is more likely than not, its most probable command: ``located``
  claims a loss to within the measure's ``+-m`` samples, and a loss whose
  posterior is spread over neighbouring commands is found there.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import maximum_filter1d

from jitterloop.plant.effects.packet_loss import hold_lost

__all__ = ["applied_of", "refine_losses", "likely_windows", "log_posterior"]


def applied_of(u, lost) -> np.ndarray:
    """The applied input of a loss pattern (:func:`jitterloop.plant.effects.packet_loss.hold_lost`), ``u[0]``
    held before the first command (the diagnosis's convention)."""
    u = np.asarray(u, float)
    return hold_lost(u, lost, u_init=float(u[0]) if u.size else 0.0)


def log_posterior(u, r0, g, d: int, sigma2: float, p: float, lost) -> float:
    """Log posterior (up to a constant) of a loss pattern: Gaussian output error plus the Bernoulli prior.

    ``r0`` is the output residual of the loss-free prediction; the pattern's
    output error is the applied-input error ``a - u`` through the pulse
    response ``g`` delayed ``d`` whole samples.
    """
    u = np.asarray(u, float)
    lost = np.asarray(lost, bool)
    e = np.convolve(applied_of(u, lost) - u, g)[: max(u.size - d, 0)]
    r = np.asarray(r0, float).copy()
    r[d:d + e.size] -= e
    k = int(lost.sum())
    return float(-(r @ r) / (2.0 * sigma2) + k * np.log(p) + (u.size - k) * np.log1p(-p))


def refine_losses(u, r0, g, d: int, sigma2: float, p: float, lost, sweeps: int = 6) -> np.ndarray:
    """Exact single-command flips from ``lost`` while any raises :func:`log_posterior` (a local optimum).

    Parameters
    ----------
    u : ndarray
        Commands.
    r0 : ndarray
        Output residual of the loss-free prediction.
    g : ndarray
        Output response to a one-sample unit pulse of the applied input.
    d : int
        Whole-sample delay of that response.
    sigma2 : float
        White measurement-noise variance.
    p : float
        Loss rate (the prior of each command).
    lost : ndarray of bool
        Starting pattern (the mean-field MAP decisions).
    sweeps : int
        Forward sweeps at most; stops early when a sweep flips nothing.

    Returns the refined loss pattern (a flip that changes nothing, inside a
    hold of equal values, is taken or not by the prior alone).
    """
    u = np.asarray(u, float)
    n = u.size
    lost = np.asarray(lost, bool).copy()
    a = applied_of(u, lost)
    r = np.asarray(r0, float).copy()
    e = np.convolve(a - u, g)[: max(n - d, 0)]
    r[d:d + e.size] -= e
    logit = float(np.log(p / (1.0 - p)))
    for _ in range(sweeps):
        flips = 0
        for k in range(n):
            j = k + 1
            while j < n and lost[j]:
                j += 1
            new = (a[k - 1] if k else u[0]) if not lost[k] else u[k]
            prior = logit if not lost[k] else -logit
            da = new - a[k]
            if da == 0.0:
                if prior > 0.0:
                    lost[k] = not lost[k]
                    flips += 1
                continue
            if k + d >= n:
                continue  # no output shows it: the prior decides (it is not lost)
            dy = da * np.convolve(np.ones(j - k), g)[: n - k - d]
            rk = r[k + d:k + d + dy.size]
            gain = (2.0 * (rk @ dy) - dy @ dy) / (2.0 * sigma2) + prior
            if gain > 0.0:
                lost[k] = not lost[k]
                a[k:j] = new
                rk -= dy
                flips += 1
        if not flips:
            break
    return lost


def likely_windows(q, m: int) -> np.ndarray:
    """Commands that are the most probable loss of a ``2 m + 1`` window where a loss is more likely than not.

    ``P(some loss within +-m of k) = 1 - prod_j (1 - q_j)`` (the posteriors
    taken as independent); command ``k`` is marked when that exceeds one
    half and ``q_k`` is the largest of its window.

    Examples
    --------
    >>> likely_windows([0.0, 0.3, 0.35, 0.2, 0.0, 0.0, 0.0, 0.1], 1).astype(int).tolist()
    [0, 0, 1, 0, 0, 0, 0, 0]
    """
    q = np.clip(np.asarray(q, float), 0.0, 1.0 - 1e-12)
    w = 2 * int(m) + 1
    none = np.convolve(np.log1p(-q), np.ones(w), "same")
    peak = (q > 0.0) & (q >= maximum_filter1d(q, w, mode="constant"))
    return peak & (1.0 - np.exp(none) > 0.5)
