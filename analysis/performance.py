"""Step-response and effort metrics of one run: IAE, ITAE, overshoot, settling, control effort.

Two routes, clearly labelled, as for the ISE (:mod:`jitterloop.analysis.ise`):

*sampled*
    From the samples ``e(kh) = r(kh) - y(kh)`` alone, rectangle rule like the
    paper's ISE: ``IAE = h sum |e_k|``, ``ITAE = h sum (t_k - t_s) |e_k|``.
*continuous*
    From the exact output trajectory ``y(t)`` between samples. The plant's
    flow is evaluated in closed form (modal ``e^{At}``) on a fine grid that
    contains every breakpoint (actuation instants, reference changes, the
    window's ends); ``|e|`` is integrated with the trapezoid rule split at
    zero crossings, so the only error is the ``O(dt^2)`` interpolation error
    of a smooth function (``dt = h / points_per_period``; 200 points per
    period give a relative error below ``1e-5`` on the paper's runs, see the
    tests). Settling instants are refined to rounding by root finding on the
    exact trajectory.

Time in ITAE is measured from the latest reference change (a square wave is
a train of steps): ``t_s`` is the instant of the step that ``t`` belongs to.
A step of the reference at sample ``k`` (``r_k != r_{k-1}``, with ``r = 0``
before the run) starts a segment that ends at the next step or at the last
sample; the metrics of a step are taken over its segment clipped to the
window. Steps are those that start inside the window.

Definitions (Astrom and Murray, *Feedback Systems*, 2nd ed., sec. 5.3 and
Franklin, Powell, Emami-Naeini, *Feedback Control of Dynamic Systems*,
sec. 3.4): for a step of amplitude ``A`` to the level ``r1``

* overshoot ``= max(0, max_t sign(A) (y - r1)) / |A|`` (a fraction);
* settling time: the time from the step after which ``|y - r1| <= band |A|``
  for the rest of the segment (``band = 0.02`` by default); ``nan`` when
  the output is outside the band at the segment's end.

Control effort over the window: ``energy = int u^2 dt`` (sampled: ``h sum
u_k^2``; continuous: exact, ``u(t)`` is the piecewise-constant input as
applied at the plant), and the increments: total variation ``sum |du|``,
``sum du^2`` and ``max |du|`` (sampled: ``du_k = u_k - u_{k-1}``;
continuous: the jumps of the applied ``u(t)``), plus ``max |u|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from scipy.optimize import brentq

from jitterloop.plant.discretize import zoh_step
from jitterloop.plant.lti import LtiPlant, PlantPreset

from jitterloop.analysis.ise import in_window
from jitterloop.analysis.runlog import RunLog

__all__ = [
    "StepMetrics",
    "EffortMetrics",
    "RouteMetrics",
    "Trajectory",
    "Performance",
    "reference_steps",
    "output_trajectory",
    "trajectory",
    "sampled_metrics",
    "continuous_metrics",
    "performance",
]

_EPS = 1e-9


class _Fields:
    """Unpack a frozen dataclass like a tuple (python-control's time response)."""

    def __iter__(self):
        return iter(tuple(getattr(self, f.name) for f in fields(self)))


@dataclass(frozen=True)
class StepMetrics(_Fields):
    """Metrics of one reference step.

    Attributes
    ----------
    t_step, t_end : float
        Start of the step and end of its segment (clipped to the window); the
        sampled route uses the samples in ``[t_step, t_end)``, the continuous
        route the interval ``[t_step, t_end]``.
    r_from, r_to : float
        Reference before and after.
    iae, itae : float
        ``int |e|`` and ``int (t - t_step) |e|`` over the segment.
    overshoot : float
        Fraction of the step amplitude (0 when the output never crosses ``r_to``).
    settling_time : float
        Seconds after ``t_step`` (``nan``: not settled within the segment).
    """

    t_step: float
    t_end: float
    r_from: float
    r_to: float
    iae: float
    itae: float
    overshoot: float
    settling_time: float


@dataclass(frozen=True)
class EffortMetrics(_Fields):
    """Control effort and its increments over the window (see module notes)."""

    energy: float
    max_abs: float
    total_variation: float
    increment_energy: float
    max_abs_increment: float


@dataclass(frozen=True)
class RouteMetrics(_Fields):
    """All metrics of one route (``"sampled"`` or ``"continuous"``)."""

    route: str
    iae: float
    itae: float
    steps: tuple[StepMetrics, ...]
    effort: EffortMetrics


@dataclass(frozen=True)
class Trajectory(_Fields):
    """Exact continuous signals on a grid: time, held reference, output, applied input."""

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray

    @property
    def e(self) -> np.ndarray:
        """``r - y``."""
        return self.r - self.y


@dataclass(frozen=True)
class Performance(_Fields):
    """Sampled and continuous metrics of one run over one window."""

    window: tuple[float, float]
    band: float
    sampled: RouteMetrics
    continuous: RouteMetrics


# --------------------------------------------------------------------------- reference steps


def reference_steps(t, r, r_before: float = 0.0) -> list[tuple[int, float, float]]:
    """Sample indices where the reference changes: ``[(k, r_from, r_to), ...]``.

    Examples
    --------
    >>> reference_steps([0, 1, 2, 3], [1, 1, -1, -1])
    [(0, 0.0, 1.0), (2, 1.0, -1.0)]
    """
    r = np.asarray(r, float)
    prev = np.concatenate([[r_before], r[:-1]])
    return [(int(k), float(prev[k]), float(r[k])) for k in np.flatnonzero(r != prev)]


def _segments(t, steps, window, t_last):
    """``(t_step, t_end, r_from, r_to)`` of the steps that start in the window."""
    lo, hi = window
    out = []
    starts = [t[k] for k, _, _ in steps]
    for i, (k, r0, r1) in enumerate(steps):
        ts = float(t[k])
        if ts < lo - _EPS or ts >= hi - _EPS:
            continue
        nxt = starts[i + 1] if i + 1 < len(steps) else t_last
        out.append((ts, float(min(nxt, hi, t_last)), r0, r1))
    return out


def _last_step_time(t_query, step_times, t0: float) -> np.ndarray:
    """Instant of the latest reference change at or before each query time."""
    st = np.asarray(step_times, float)
    if st.size == 0:
        return np.full(np.shape(t_query), t0)
    i = np.searchsorted(st, np.asarray(t_query) + _EPS, side="right") - 1
    return np.where(i >= 0, st[np.maximum(i, 0)], t0)


# --------------------------------------------------------------------------- exact trajectory


def _input_pieces(x0, t_apply, u_apply, t0, plant):
    """Starts, inputs and states at the start of every piece of constant input."""
    starts = np.concatenate([[t0], np.asarray(t_apply, float)])
    inputs = np.concatenate([[0.0], np.asarray(u_apply, float)])
    keep = starts >= t0
    starts, inputs = starts[keep], inputs[keep]
    states = np.empty((starts.size, plant.order))
    x = np.asarray(x0, float).reshape(plant.order).copy()
    states[0] = x
    for i in range(1, starts.size):
        E, G = zoh_step(plant, starts[i] - starts[i - 1])
        x = E @ x + G[:, 0] * inputs[i - 1]
        states[i] = x
    return starts, inputs, states


def output_trajectory(plant: LtiPlant, x0, t_apply, u_apply, t_query, t0: float = 0.0):
    """Exact ``y(t)`` and the applied ``u(t)`` at the instants ``t_query``.

    The input is 0 from ``t0`` until the first actuation and then holds each
    applied value (right-continuous). Within a piece of constant input the
    flow is ``y(t_i + s) = C e^{As} x_i + C int_0^s e^{Av} dv B u_i``,
    evaluated for all query points at once through the eigen-decomposition of
    ``A`` (a defective ``A`` falls back to one matrix exponential per point).

    Examples
    --------
    Step into ``1/(s+1)`` applied at ``t = 1``:

    >>> from jitterloop.plant.lti import plant_from_tf
    >>> y, u = output_trajectory(plant_from_tf([1.0], [1.0, 1.0]), [0.0], [1.0], [1.0], [0.5, 2.0])
    >>> np.round(y, 6).tolist(), u.tolist()
    ([0.0, 0.632121], [0.0, 1.0])
    """
    tq = np.asarray(t_query, float)
    starts, inputs, states = _input_pieces(x0, t_apply, u_apply, t0, plant)
    j = np.clip(np.searchsorted(starts, tq, side="right") - 1, 0, None)
    s = tq - starts[j]
    if np.any(s < -_EPS):
        raise ValueError(f"expected query times >= t0 = {t0}")
    s = np.maximum(s, 0.0)
    C = plant.C[0]
    lam, V = np.linalg.eig(plant.A)
    if np.linalg.cond(V) < 1e6:
        Vinv = np.linalg.inv(V)
        CV = C @ V
        VB = Vinv @ plant.B[:, 0]
        z = lam[None, :] * s[:, None]
        ez = np.exp(z)
        small = np.abs(z) < 1e-6
        with np.errstate(divide="ignore", invalid="ignore"):
            phi = np.where(small, s[:, None] * (1 + z / 2), (ez - 1) / np.where(lam == 0, 1, lam)[None, :])
        modes = states[j] @ Vinv.T  # V^-1 x_j, row-wise
        y = (ez * modes) @ CV + (phi * VB[None, :]) @ CV * inputs[j]
        y = y.real
    else:  # pragma: no cover - the paper's plants are diagonalisable
        y = np.empty(tq.size)
        for i, (jj, ss) in enumerate(zip(j, s)):
            E, G = zoh_step(plant, ss)
            y[i] = C @ (E @ states[jj] + G[:, 0] * inputs[jj])
    return y, inputs[j]


def _grid(breaks, h: float, points_per_period: int) -> np.ndarray:
    """Breakpoints plus a uniform sub-grid of about ``h / points_per_period``."""
    breaks = np.unique(np.asarray(breaks, float))
    dt = h / points_per_period
    pieces = [breaks[:1]]
    for a, b in zip(breaks[:-1], breaks[1:]):
        m = max(int(math.ceil((b - a) / dt)), 1)
        pieces.append(a + (b - a) * np.arange(1, m + 1) / m)
    return np.concatenate(pieces)


def trajectory(log: RunLog, plant: LtiPlant, window=None, points_per_period: int = 200) -> Trajectory:
    """The exact continuous signals of a run over ``window`` (default: the whole run).

    The grid holds every actuation instant, every sampling instant and the
    window's ends, with ``points_per_period`` points per sampling period in
    between. At an actuation instant the grid point carries the new input; at
    a reference change inside the window the instant appears twice, first
    with the old reference, then with the new one.
    """
    t_apply, u_apply = log.applied_inputs()
    lo, hi = (float(log.t[0]), float(log.t[-1])) if window is None else map(float, window)
    breaks = np.concatenate([t_apply, log.t, [lo, hi]])
    breaks = breaks[(breaks >= lo) & (breaks <= hi)]
    tg = _grid(breaks, log.h, points_per_period)
    x0 = log.x0 if log.x0.size else np.zeros(plant.order)
    y, u = output_trajectory(plant, x0, t_apply, u_apply, tg, t0=0.0)
    ir = np.searchsorted(log.t, tg + _EPS, side="right") - 1
    r = np.where(ir >= 0, log.r[np.maximum(ir, 0)], 0.0)
    # A reference change is a jump: repeat its grid point carrying the value
    # from the left, so no trapezoid straddles the discontinuity.
    r_left = np.where(ir >= 1, log.r[np.maximum(ir - 1, 0)], 0.0)
    at_sample = np.abs(tg - log.t[np.maximum(ir, 0)]) <= _EPS
    jump = np.flatnonzero(at_sample & (r_left != r) & (tg > lo + _EPS))
    tg = np.insert(tg, jump, tg[jump])
    y = np.insert(y, jump, y[jump])
    u = np.insert(u, jump, u[jump - 1] if jump.size else u[jump])
    r = np.insert(r, jump, r_left[jump])
    return Trajectory(tg, r, y, u)


# --------------------------------------------------------------------------- integrals


def _abs_integral_pieces(t, f) -> np.ndarray:
    """Per-interval ``int |f|`` of the piecewise-linear interpolant (exact for it)."""
    dt = np.diff(t)
    f0, f1 = f[:-1], f[1:]
    same = f0 * f1 >= 0
    a0, a1 = np.abs(f0), np.abs(f1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = (f0**2 + f1**2) / (2 * (a0 + a1))
    return np.where(same, 0.5 * (a0 + a1), np.nan_to_num(cross)) * dt


def _abs_integral(t, f, weight=None) -> float:
    """``int w |f| dt`` on a grid; ``weight`` is evaluated at interval midpoints."""
    if t.size < 2:
        return 0.0
    pieces = _abs_integral_pieces(t, f)
    if weight is not None:
        pieces = pieces * weight
    return float(pieces.sum())


# --------------------------------------------------------------------------- sampled route


def _sampled_effort(log: RunLog, mask) -> EffortMetrics:
    u = log.u
    du = np.diff(np.concatenate([[0.0], u]))[mask]
    uw = u[mask]
    if uw.size == 0:
        return EffortMetrics(0.0, 0.0, 0.0, 0.0, 0.0)
    return EffortMetrics(
        float(log.h * np.sum(uw**2)),
        float(np.max(np.abs(uw))),
        float(np.sum(np.abs(du))),
        float(np.sum(du**2)),
        float(np.max(np.abs(du))),
    )


def _settle_sampled(t, e, ts, te, amp, band) -> float:
    m = (t >= ts - _EPS) & (t < te - _EPS) if te > ts else np.zeros(t.size, bool)
    if not m.any():
        return math.nan
    tt, ee = t[m], e[m]
    out = np.flatnonzero(np.abs(ee) > band * abs(amp))
    if out.size == 0:
        return 0.0
    if out[-1] == tt.size - 1:
        return math.nan
    return float(tt[out[-1] + 1] - ts)


def sampled_metrics(log: RunLog, window, band: float = 0.02) -> RouteMetrics:
    """The sampled route: from the samples only (rectangle rule, as the paper's ISE).

    Examples
    --------
    See :func:`performance`.
    """
    t, e, h = log.t, log.r - log.y, log.h
    mask = in_window(t, window)
    steps = reference_steps(t, log.r)
    step_times = [t[k] for k, _, _ in steps]
    ts_of = _last_step_time(t, step_times, 0.0)
    iae = float(h * np.sum(np.abs(e[mask])))
    itae = float(h * np.sum(((t - ts_of) * np.abs(e))[mask]))
    out = []
    for ts, te, r0, r1 in _segments(t, steps, window, float(t[-1])):
        m = (t >= ts - _EPS) & (t < te - _EPS)
        es = (r1 - log.y)[m]
        amp = r1 - r0
        overshoot = max(0.0, float(np.max(np.sign(amp) * -es))) / abs(amp) if es.size else 0.0
        out.append(
            StepMetrics(
                ts, te, r0, r1,
                float(h * np.sum(np.abs(es))),
                float(h * np.sum((t[m] - ts) * np.abs(es))),
                overshoot,
                _settle_sampled(t, r1 - log.y, ts, te, amp, band),
            )
        )
    return RouteMetrics("sampled", iae, itae, tuple(out), _sampled_effort(log, mask))


# --------------------------------------------------------------------------- continuous route


def _continuous_effort(log: RunLog, window) -> EffortMetrics:
    lo, hi = map(float, window)
    t_apply, u_apply = log.applied_inputs()
    starts = np.concatenate([[0.0], t_apply])
    values = np.concatenate([[0.0], u_apply])
    ends = np.append(starts[1:], max(hi, starts[-1]))
    dur = np.clip(np.minimum(ends, hi) - np.maximum(starts, lo), 0.0, None)
    live = (ends > lo) & (starts < hi)
    energy = float(np.sum(dur * values**2))
    max_abs = float(np.max(np.abs(values[live]))) if live.any() else 0.0
    jumps = np.diff(values)  # jump at starts[1:]
    jw = jumps[(starts[1:] >= lo - _EPS) & (starts[1:] <= hi + _EPS)]
    if jw.size == 0:
        return EffortMetrics(energy, max_abs, 0.0, 0.0, 0.0)
    return EffortMetrics(energy, max_abs, float(np.sum(np.abs(jw))), float(np.sum(jw**2)), float(np.max(np.abs(jw))))


def _settle_continuous(plant, x0, t_apply, u_apply, tr: Trajectory, ts, te, r1, amp, band) -> float:
    m = (tr.t >= ts - _EPS) & (tr.t <= te + _EPS)
    tt, dev = tr.t[m], np.abs(r1 - tr.y[m])
    tol = band * abs(amp)
    out = np.flatnonzero(dev > tol)
    if out.size == 0:
        return 0.0
    i = out[-1]
    if i == tt.size - 1:
        return math.nan
    f = lambda s: abs(r1 - output_trajectory(plant, x0, t_apply, u_apply, [s])[0][0]) - tol
    a, b = float(tt[i]), float(tt[i + 1])
    if f(a) > 0 > f(b):
        return float(brentq(f, a, b, xtol=1e-12) - ts)
    return float(b - ts)  # the band is crossed at an input jump (grid point)


def continuous_metrics(
    log: RunLog, plant: LtiPlant, window, band: float = 0.02, points_per_period: int = 200
) -> RouteMetrics:
    """The continuous route: from the exact trajectory between samples (see module notes)."""
    lo, hi = map(float, window)
    tr = trajectory(log, plant, (lo, hi), points_per_period)
    t_apply, u_apply = log.applied_inputs()
    x0 = log.x0 if log.x0.size else np.zeros(plant.order)
    steps = reference_steps(log.t, log.r)
    step_times = [log.t[k] for k, _, _ in steps]
    mid = 0.5 * (tr.t[:-1] + tr.t[1:])
    iae = _abs_integral(tr.t, tr.e)
    itae = _abs_integral(tr.t, tr.e, mid - _last_step_time(mid, step_times, 0.0))
    out = []
    for ts, te, r0, r1 in _segments(log.t, steps, (lo, hi), float(log.t[-1])):
        m = (tr.t >= ts - _EPS) & (tr.t <= te + _EPS)
        tt, es = tr.t[m], r1 - tr.y[m]
        amp = r1 - r0
        mids = 0.5 * (tt[:-1] + tt[1:])
        overshoot = max(0.0, float(np.max(np.sign(amp) * -es))) / abs(amp) if es.size else 0.0
        out.append(
            StepMetrics(
                ts, te, r0, r1,
                _abs_integral(tt, es),
                _abs_integral(tt, es, mids - ts),
                overshoot,
                _settle_continuous(plant, x0, t_apply, u_apply, tr, ts, te, r1, amp, band),
            )
        )
    return RouteMetrics("continuous", iae, itae, tuple(out), _continuous_effort(log, (lo, hi)))


def performance(
    log: RunLog, preset: PlantPreset, window=None, band: float = 0.02, points_per_period: int = 200
) -> Performance:
    """Sampled and continuous IAE, ITAE, per-step metrics and effort of one run.

    Parameters
    ----------
    log : RunLog
    preset : PlantPreset
        The plant (for the continuous route) and the paper's window.
    window : (float, float), optional
        Evaluation window; default ``preset.ise_window`` (section 5 of the paper).
    band : float
        Settling band as a fraction of the step amplitude.
    points_per_period : int
        Grid density of the continuous route.

    Examples
    --------
    >>> from jitterloop.plant.lti import preset as get
    >>> t = np.arange(10.0)
    >>> log = RunLog(1.0, np.arange(10), t, np.ones(10), 1 - 0.5 ** t, np.zeros(10), t, np.zeros(10),
    ...              np.zeros((10, 1)), ("a1",))
    >>> round(sampled_metrics(log, (0, 9)).iae, 4)    # sum 0.5^k, k = 0..9
    1.998
    """
    window = tuple(map(float, preset.ise_window if window is None else window))
    return Performance(
        window,
        band,
        sampled_metrics(log, window, band),
        continuous_metrics(log, preset.plant, window, band, points_per_period),
    )
