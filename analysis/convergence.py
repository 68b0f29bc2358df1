"""Convergence of the identified parameters: when each estimate settles, and how far from theory.

For every parameter of a run's RLS estimate ``theta_k`` (:attr:`RunLog.theta`,
the estimate after sample ``k``) this module finds the first sample from
which the estimate *enters and stays* within a band around

* its own final value (``k_final``: when identification stops moving), and
* the theoretical value (``k_theory``: when it is right), ``None`` if it
  never stays there.

The band's half-width is ``atol + rtol |ref|`` (the convention of
``numpy.isclose``), so parameters near zero (model 2's ``b_{n+1}`` under a
tiny delay) get an absolute band. The theory is the paper's: for model 1 the
zero-delay discretisation (the "T" rows of Tables 3-5,
:func:`jitterloop.analysis.theory.zero_delay_params`); for model 2 the parameters of
``E[Gamma0]``, ``E[Gamma1]`` under the delay distribution
(:func:`jitterloop.analysis.theory.expected_model2_params`), which an unbiased RLS
tends to under i.i.d. delays (Astrom and Wittenmark, *Adaptive Control*, 2nd
ed., sec. 2.4 for the consistency of least squares). Model 1 under a
variable delay is biased by construction, so its ``k_theory`` measures the
bias, not a failure of the estimator.

:func:`convergence_spread` summarises the same scenario over many seeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from jitterloop.plant.delays import DelayProfile
from jitterloop.plant.lti import LtiPlant

from jitterloop.analysis.ise import in_window
from jitterloop.analysis.runlog import RunLog
from jitterloop.analysis.theory import expected_model2_params, zero_delay_params

__all__ = [
    "DEFAULT_RTOL",
    "DEFAULT_ATOL",
    "ParamConvergence",
    "Convergence",
    "ParamSpread",
    "theory_params",
    "settling_index",
    "convergence",
    "convergence_spread",
]

#: Default band: 5 % of the reference value plus 0.005 absolute.
DEFAULT_RTOL = 0.05
DEFAULT_ATOL = 0.005


class _Fields:
    def __iter__(self):
        return iter(tuple(getattr(self, f.name) for f in fields(self)))


@dataclass(frozen=True)
class ParamConvergence(_Fields):
    """Convergence of one parameter in one run.

    Attributes
    ----------
    name : str
    final : float
        Estimate at the last sample of the window.
    theory : float
    error : float
        ``final - theory``.
    k_final, t_final : int, float
        First sample (and its time) from which the estimate stays within the
        band around ``final``.
    k_theory, t_theory : int or None, float
        The same around ``theory`` (``None`` and ``nan``: not within it at the end).
    """

    name: str
    final: float
    theory: float
    error: float
    k_final: int
    t_final: float
    k_theory: int | None
    t_theory: float


@dataclass(frozen=True)
class Convergence(_Fields):
    """Convergence of every parameter of one run (index it by name)."""

    params: tuple[ParamConvergence, ...]
    rtol: float
    atol: float
    window: tuple[float, float]

    def __getitem__(self, name: str) -> ParamConvergence:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(f"no parameter {name!r}; parameters: {', '.join(p.name for p in self.params)}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)


@dataclass(frozen=True)
class ParamSpread(_Fields):
    """One parameter of one scenario over seeds.

    Attributes
    ----------
    name : str
    n : int
        Runs.
    final_median, final_min, final_max, final_std : float
        Final estimate over seeds (``std`` with ``ddof = 0``).
    theory : float
    error_median, error_rms : float
        ``final - theory`` over seeds.
    k_final_median, k_final_max : float
    k_theory_median : float
        Over the runs that reached the theory band (``nan`` if none did).
    theory_reached : int
        Runs that ended within the theory band.
    """

    name: str
    n: int
    final_median: float
    final_min: float
    final_max: float
    final_std: float
    theory: float
    error_median: float
    error_rms: float
    k_final_median: float
    k_final_max: float
    k_theory_median: float
    theory_reached: int


def theory_params(plant: LtiPlant, h: float, model: int, profile: DelayProfile | None = None) -> dict[str, float]:
    """The theory a model's estimate is compared with (see the module notes).

    Examples
    --------
    >>> from jitterloop.plant.lti import preset
    >>> from jitterloop.plant.delays import delay_profile
    >>> p = preset("first")
    >>> th = theory_params(p.plant, p.h, 2, delay_profile("rd100", p.h, p.ref_delay))
    >>> sorted(th), round(th["b1"] + th["b2"], 4)   # E[Gamma0 + Gamma1] = Gamma(0)
    (['a1', 'b1', 'b2'], 0.1306)
    """
    if model == 1:
        return zero_delay_params(plant, h)
    if model == 2:
        if profile is None:
            raise ValueError("model 2's theory needs the delay profile (expected Gamma0, Gamma1)")
        return expected_model2_params(plant, profile)
    raise ValueError(f"unknown model {model!r}; valid models: 1, 2")


def settling_index(x, ref: float, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL) -> int | None:
    """First index from which ``x`` stays within ``atol + rtol |ref|`` of ``ref``.

    ``None`` when the last value is outside the band.

    Examples
    --------
    >>> settling_index([0.0, 1.0, 0.5, 0.99, 1.0], 1.0, rtol=0.0, atol=0.02)
    3
    >>> settling_index([1.0, 0.0], 1.0) is None
    True
    """
    x = np.asarray(x, float)
    outside = ~(np.abs(x - ref) <= atol + rtol * abs(ref))  # NaN counts as outside
    if outside.size == 0 or outside[-1]:
        return None
    idx = np.flatnonzero(outside)
    return 0 if idx.size == 0 else int(idx[-1] + 1)


def convergence(
    log: RunLog,
    theory: dict[str, float],
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    window=None,
) -> Convergence:
    """Per-parameter convergence of one run.

    Parameters
    ----------
    log : RunLog
    theory : dict
        Theoretical value per parameter name (:func:`theory_params`).
    rtol, atol : float
        Band half-width ``atol + rtol |ref|``.
    window : (float, float), optional
        Sampling instants considered (default: the whole run, from the first
        sample to the paper's "parameters at the end of the test").

    Returns
    -------
    Convergence
    """
    window = (float(log.t[0]), float(log.t[-1])) if window is None else tuple(map(float, window))
    idx = np.flatnonzero(in_window(log.t, window))
    if idx.size == 0:
        raise ValueError(f"no samples in window {window}: the run spans {log.t[0]:g}..{log.t[-1]:g} s")
    out = []
    for j, name in enumerate(log.names):
        if name not in theory:
            raise ValueError(f"no theory for parameter {name!r}; theory has {', '.join(theory)}")
        x = log.theta[idx, j]
        final, th = float(x[-1]), float(theory[name])
        kf = settling_index(x, final, rtol, atol)
        kt = settling_index(x, th, rtol, atol)
        out.append(
            ParamConvergence(
                name, final, th, final - th,
                int(log.k[idx[kf]]), float(log.t[idx[kf]]),
                None if kt is None else int(log.k[idx[kt]]),
                math.nan if kt is None else float(log.t[idx[kt]]),
            )
        )
    return Convergence(tuple(out), rtol, atol, window)


def convergence_spread(results) -> tuple[ParamSpread, ...]:
    """Spread over seeds of :class:`Convergence` results of one scenario.

    Examples
    --------
    >>> a = Convergence((ParamConvergence("a1", -0.86, -0.87, 0.01, 5, 14.0, 6, 16.8),), 0.05, 0.005, (0, 1))
    >>> b = Convergence((ParamConvergence("a1", -0.88, -0.87, -0.01, 7, 19.6, None, float("nan")),), 0.05, 0.005, (0, 1))
    >>> s = convergence_spread([a, b])[0]
    >>> s.n, round(s.final_median, 3), round(s.error_rms, 3), s.k_theory_median, s.theory_reached
    (2, -0.87, 0.01, 6.0, 1)
    """
    results = list(results)
    if not results:
        raise ValueError("expected at least one convergence result")
    names = results[0].names
    out = []
    for name in names:
        ps = [r[name] for r in results]
        final = np.array([p.final for p in ps])
        err = np.array([p.error for p in ps])
        kf = np.array([p.k_final for p in ps], float)
        kt = np.array([p.k_theory for p in ps if p.k_theory is not None], float)
        out.append(
            ParamSpread(
                name, len(ps),
                float(np.median(final)), float(final.min()), float(final.max()), float(final.std()),
                ps[0].theory,
                float(np.median(err)), float(np.sqrt(np.mean(err**2))),
                float(np.median(kf)), float(kf.max()),
                float(np.median(kt)) if kt.size else math.nan,
                int(kt.size),
            )
        )
    return tuple(out)
