"""Per-run metrics of the paper: ISE (sampled and continuous), divergence, parameters."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jitterloop.plant.lti import PlantPreset

from jitterloop.analysis.ise import continuous_ise, in_window, sampled_ise
from jitterloop.analysis.runlog import RunLog

__all__ = ["DIVERGENCE_BOUND", "RunMetrics", "run_metrics"]

#: A run has diverged when ``|y|`` exceeds this inside the evaluation window
#: (start-up excluded, as for the ISE), or when ``y`` is ever non-finite: 100
#: times the reference amplitude, far outside any controlled response. A
#: start-up transient that the loop recovers from is not divergence (model 2
#: under ``gam`` can peak above 100 while it learns the delay term); it shows
#: in ``max_abs_y``.
DIVERGENCE_BOUND = 100.0


@dataclass(frozen=True)
class RunMetrics:
    """Metrics of one run.

    Attributes
    ----------
    ise : float or None
        The paper's ISE, ``h * sum e(kh)^2`` over the window; ``None`` when the
        run diverged.
    ise_continuous : float or None
        The exact integral of ``(r - y)^2`` over the window (``None`` when
        diverged).
    diverged : bool
        ``|y| > DIVERGENCE_BOUND`` inside the window, or ``y`` non-finite.
    max_abs_y : float
        Over the whole run, start-up included.
    max_abs_y_window : float
    params : dict
        Final estimate in the paper's sign convention.
    """

    ise: float | None
    ise_continuous: float | None
    diverged: bool
    max_abs_y: float
    max_abs_y_window: float
    params: dict[str, float]

    def __iter__(self):
        yield from (self.ise, self.ise_continuous, self.diverged, self.max_abs_y, self.max_abs_y_window, self.params)


def run_metrics(log: RunLog, preset: PlantPreset, window=None, continuous=continuous_ise) -> RunMetrics:
    """ISE over ``window`` (default: the paper's) and the final parameters.

    ``continuous`` computes the continuous ISE (default
    :func:`~jitterloop.analysis.ise.continuous_ise`; campaigns pass the
    vectorised :func:`~jitterloop.analysis.ise.continuous_ise_segments`, equal to rounding).
    """
    window = preset.ise_window if window is None else window
    max_abs_y = float(np.max(np.abs(log.y)))
    inside = in_window(log.t, window)
    max_abs_y_window = float(np.max(np.abs(log.y[inside]))) if inside.any() else 0.0
    diverged = bool(max_abs_y_window > DIVERGENCE_BOUND or not np.all(np.isfinite(log.y)))
    if diverged:
        ise = ise_c = None
    else:
        ise = sampled_ise(log.t, log.r - log.y, log.h, window)
        t_apply, u_apply = log.applied_inputs()
        x0 = log.x0 if log.x0.size else np.zeros(preset.plant.order)
        ise_c = continuous(preset.plant, x0, t_apply, u_apply, log.t, log.r, window)
    return RunMetrics(ise, ise_c, diverged, max_abs_y, max_abs_y_window, log.params())
