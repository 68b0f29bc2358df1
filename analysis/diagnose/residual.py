"""Residual analysis: where the mismatch is, and what it follows.

- :func:`energy_windows`: the record cut into equal windows with each one's
  share of the residual energy; :func:`located_windows` merges the windows
  holding clearly more than their share.
- :func:`innovations`: the residual whitened by the nominal model's
  denominator ``A(q)`` (the equation error): an unmodelled input effect then
  shows up at the lags where it enters, not smeared by the plant's memory.
- :func:`signal_correlations`: the largest correlation of the innovations
  with ``u``, its increments ``du``, ``sign(u)``, ``|u|``, the (simulated)
  output's level and velocity and the sampling grid ``(-1)^k``, over lags ``0..L``.
- :func:`resid_test`: MATLAB ``resid``'s two tests: whiteness (autocorrelation
  of the residual, lags 1..25) and independence from the input
  (cross-correlation, lags -25..25), against the 99 % band ``2.576 / sqrt(N)``.
- :func:`heteroscedasticity`: Koenker's studentised Breusch-Pagan test of the
  squared innovations (whitened by :func:`ma_whiten`) against squared input
  increments, the fingerprint of a *variable* delay (its random part scales
  with ``du``).
- :func:`effective_samples`: ``N / (1 + 2 sum rho_k)``, the number of
  independent samples a coloured residual is worth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats
from scipy.optimize import least_squares
from scipy.signal import lfilter

__all__ = [
    "Window",
    "ResidTest",
    "energy_windows",
    "located_windows",
    "innovations",
    "signal_correlations",
    "resid_test",
    "heteroscedasticity",
    "ma_whiten",
    "effective_samples",
    "lattice_step",
    "RESID_LAGS",
    "BAND_99",
]

RESID_LAGS = 25
BAND_99 = 2.5758293035489  # two-sided 99 % normal quantile


@dataclass(frozen=True)
class Window:
    """A time window and its share of the residual energy (0..1)."""

    t_start: float
    t_end: float
    share: float


def energy_windows(t, res, n_windows: int = 20) -> list[Window]:
    """Equal-length windows with their share of ``sum(res^2)``."""
    t = np.asarray(t, float)
    e2 = np.asarray(res, float) ** 2
    n = t.size
    n_windows = max(1, min(n_windows, n))
    edges = np.linspace(0, n, n_windows + 1).astype(int)
    total = e2.sum() or 1.0
    h = t[1] - t[0] if n > 1 else 0.0
    return [
        Window(float(t[a]), float(t[b - 1] + h), float(e2[a:b].sum() / total))
        for a, b in zip(edges[:-1], edges[1:])
        if b > a
    ]


def located_windows(windows: list[Window], factor: float = 1.5, max_spans: int = 5) -> list[Window]:
    """Merge neighbouring windows whose share exceeds ``factor`` times the uniform share.

    Returns the spans ranked by energy share, at most ``max_spans``. When the
    residual is spread evenly (no window stands out) this is empty.
    """
    if not windows:
        return []
    fair = 1.0 / len(windows)
    spans: list[Window] = []
    cur = None
    for w in windows:
        if w.share > factor * fair:
            cur = w if cur is None else Window(cur.t_start, w.t_end, cur.share + w.share)
        else:
            if cur is not None:
                spans.append(cur)
            cur = None
    if cur is not None:
        spans.append(cur)
    return sorted(spans, key=lambda w: -w.share)[:max_spans]


def innovations(res, a) -> np.ndarray:
    """``A(q^-1) res``: the residual passed through the model denominator."""
    return lfilter(np.asarray(a, float), [1.0], np.asarray(res, float))


def _corr(x, y) -> float:
    x = x - x.mean()
    y = y - y.mean()
    d = np.sqrt((x @ x) * (y @ y))
    return float(x @ y / d) if d > 0 else 0.0


def signal_correlations(e, u, y, max_lag: int = 5) -> dict[str, tuple[float, int]]:
    """Largest ``|corr(e(k), s(k - lag))|`` over ``lag = 0..max_lag`` per signal.

    Returns ``{name: (corr, lag)}`` for ``u``, ``du``, ``sign_u``, ``abs_u``,
    ``y_level``, ``y_velocity``, ``grid``.
    """
    e = np.asarray(e, float)
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    du = np.diff(u, prepend=u[0])
    dy = np.diff(y, prepend=y[0])
    grid = (-1.0) ** np.arange(u.size)
    sigs = {"u": u, "du": du, "sign_u": np.sign(u), "abs_u": np.abs(u), "y_level": y, "y_velocity": dy, "grid": grid}
    out = {}
    n = e.size
    for name, s in sigs.items():
        best = (0.0, 0)
        for lag in range(0, min(max_lag, n - 3) + 1):
            c = _corr(e[lag:], s[: n - lag])
            if abs(c) > abs(best[0]):
                best = (c, lag)
        out[name] = best
    return out


@dataclass(frozen=True)
class ResidTest:
    """The two tests of MATLAB ``resid`` on one residual.

    Attributes
    ----------
    acf : ndarray
        Normalised autocorrelation of the residual at lags ``0..25``.
    xcf : ndarray
        Normalised cross-correlation residual/input at lags ``-25..25``
        (``xcf[25 + k] = corr(e(t), u(t - k))``).
    band : float
        The 99 % band ``2.576 / sqrt(N)``.
    white, independent : bool
        All of ``acf[1:]`` (resp. ``xcf``) inside the band.
    """

    acf: np.ndarray
    xcf: np.ndarray
    band: float
    white: bool
    independent: bool

    @property
    def acf_outside(self) -> int:
        return int(np.sum(np.abs(self.acf[1:]) > self.band))

    @property
    def xcf_outside(self) -> int:
        return int(np.sum(np.abs(self.xcf) > self.band))


def resid_test(e, u, lags: int = RESID_LAGS) -> ResidTest:
    """Whiteness and input independence of residual ``e``, lags ``-lags..lags``."""
    e = np.asarray(e, float) - np.mean(e)
    u = np.asarray(u, float) - np.mean(u)
    n = e.size
    lags = min(lags, n - 2)
    se = np.sqrt(e @ e) or 1.0
    su = np.sqrt(u @ u) or 1.0
    acf = np.array([e[k:] @ e[: n - k] for k in range(lags + 1)]) / (se * se)
    xcf = np.empty(2 * lags + 1)
    for i, k in enumerate(range(-lags, lags + 1)):
        xcf[i] = (e[k:] @ u[: n - k] if k >= 0 else e[: n + k] @ u[-k:]) / (se * su)
    band = BAND_99 / np.sqrt(n)
    return ResidTest(acf, xcf, float(band), bool(np.all(np.abs(acf[1:]) <= band)), bool(np.all(np.abs(xcf) <= band)))


def effective_samples(res, max_lag: int = 100) -> float:
    """Bartlett's effective sample size of a coloured residual.

    Sums the autocorrelation up to its first non-positive value (at most
    ``max_lag``); between 10 and ``N``.
    """
    e = np.asarray(res, float) - np.mean(res)
    n = e.size
    v = e @ e
    if v == 0 or n < 4:
        return float(n)
    s = 0.0
    for k in range(1, min(max_lag, n - 1)):
        rho = (e[k:] @ e[: n - k]) / v
        if rho <= 0:
            break
        s += rho
    return float(np.clip(n / (1.0 + 2.0 * s), min(10.0, n), n))


def ma_whiten(e, order: int) -> np.ndarray:
    """Whiten a moving-average process: ``e / C(q)`` with ``C`` fitted by prediction error.

    Why: the innovations ``A(q) r`` of an output-error residual whose noise
    is white measurement noise are an MA(``order``) process (``A`` of the
    plant's order, roots at the plant's poles, so near the unit circle for a
    slow plant). Its squares are correlated and its variance is ``sum a_i^2``
    times the noise's, which drowns a small variance change; inverting the
    fitted MA polynomial gives back (nearly) the white noise. ``C`` minimises
    ``||e / C(q)||^2`` (Levenberg-Marquardt from ``C = 1``); a fit with a root
    outside the unit circle is mirrored inside (same spectrum, stable inverse).
    """
    e = np.asarray(e, float)
    if order <= 0 or e.size < 10 * (order + 1):
        return e

    def res(c):
        return lfilter([1.0], np.concatenate([[1.0], c]), e)

    c = least_squares(res, np.zeros(order), method="lm").x
    roots = np.roots(np.concatenate([[1.0], c]))
    if roots.size and np.max(np.abs(roots)) >= 1.0:
        roots = np.where(np.abs(roots) >= 1.0, 1.0 / np.conj(roots), roots)
        roots = np.where(np.abs(roots) >= 1.0, 0.999 * roots / np.abs(roots), roots)
        c = np.real(np.poly(roots))[1:]
    return res(c)


def heteroscedasticity(e, du, lags, ma_order: int | None = None) -> float:
    """p-value of Koenker's Breusch-Pagan test: does ``e^2`` grow with ``du^2``?

    Parameters
    ----------
    e : ndarray
        The residual to test: :func:`jitterloop.analysis.diagnose.diagnose` passes the
        plain output-error residual of the mean-delay model with
        ``ma_order=0`` (white under white measurement noise); innovations
        ``A(q) r`` need the default MA whitening.
    du : ndarray
        Input increments ``u(k) - u(k-1)``.
    lags : sequence of int
        Lags ``j`` of the regressors ``du(k - j)^2``: ``1 + d .. 1 + n + d``
        for a plant of order ``n`` and ``d`` whole samples of delay.
    ma_order : int, optional
        MA order of ``e`` under the null (white measurement noise through
        ``A``); default ``len(lags) - 1``, the plant order the lags imply.
        ``0`` tests ``e`` as it is.

    Returns
    -------
    float
        One-sided p-value (small: the innovation variance rises with the
        increments, as a random actuation delay makes it).

    Notes
    -----
    With ``ma_order > 0`` the test runs on ``e`` whitened by
    :func:`ma_whiten`: the test assumes independent errors, and on the
    second-order plant the raw innovations hid every delay variation (p = 1)
    that the whitened ones show. The plain output-error residual needs no
    whitening and showed the variation best (docs/diagnosis.md).
    """
    e = np.asarray(e, float)
    du = np.asarray(du, float)
    n = e.size
    m = max(lags)
    if n - m < 10:
        return 1.0
    e = ma_whiten(e, len(lags) - 1 if ma_order is None else ma_order)
    z = np.column_stack([np.ones(n - m)] + [du[m - j: n - j] ** 2 for j in lags])
    s = e[m:] ** 2
    coef, *_ = np.linalg.lstsq(z, s, rcond=None)
    fitted = z @ coef
    ss_tot = np.sum((s - s.mean()) ** 2)
    if ss_tot == 0:
        return 1.0
    r2 = 1.0 - np.sum((s - fitted) ** 2) / ss_tot
    if np.sum(coef[1:]) <= 0:  # variance falling with du is not the delay signature
        return 1.0
    lm = (n - m) * r2
    return float(stats.chi2.sf(lm, df=len(lags)))


def lattice_step(y, min_levels_ratio: float = 3.0) -> float | None:
    """The step of a quantised signal, or ``None`` when ``y`` is not on a lattice.

    ``y`` is on a lattice of step ``q`` when every value lies within ``1e-6 q``
    of ``c + j q`` and there are at least ``min_levels_ratio`` times fewer
    distinct values than samples (a continuous signal has as many as samples).
    """
    y = np.asarray(y, float)
    levels = np.unique(y)
    if levels.size < 3 or levels.size * min_levels_ratio > y.size:
        return None
    d = np.diff(levels)
    q = float(np.min(d))
    span = float(levels[-1] - levels[0]) or 1.0
    if q <= 1e-12 * span:
        return None
    j = (levels - levels[0]) / q
    if np.max(np.abs(j - np.round(j))) > 1e-3:
        return None
    return q
