"""Free-run simulation of a (possibly augmented) model against data.

The nominal model applies ``u`` with a zero-order hold from each sample
instant plus ``input_delay``, and runs free from an initial state estimated
from the data: ``y = y_forced + O x0`` is linear in ``x0``, so ``x0`` is the
least-squares fit over the segment (no other use of the measured ``y``). The
input before the first sample is taken as ``u[0]``; ``x0`` absorbs the rest
of the unknown past. For a force effect (Coulomb friction) the initial state
is the linear estimate and the hybrid simulation runs from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from jitterloop.plant.effects import (
    DeadTime,
    SensorOffset,
    apply_outputs,
    augmented_plant,
    free_response,
    sampled_response,
    simulate,
    split_stages,
)
from jitterloop.plant.effects.output_saturation import OutputSaturation
from jitterloop.plant.discretize import discretize
from jitterloop.plant.lti import LtiPlant

__all__ = ["fit_percent", "Segment", "predict"]


def fit_percent(y, yhat) -> float:
    """MATLAB ``compare`` fit: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``.

    Examples
    --------
    >>> fit_percent([0.0, 1.0, 2.0], [0.0, 1.0, 2.0])
    100.0
    """
    y = np.asarray(y, float)
    yhat = np.asarray(yhat, float)
    den = np.linalg.norm(y - y.mean())
    if den == 0:
        return 100.0 if np.allclose(y, yhat) else float("-inf")
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den))


@dataclass
class Segment:
    """A stretch of data with the nominal plant, and caches for fast re-simulation.

    Parameters
    ----------
    plant : LtiPlant
        Nominal plant.
    h : float
    u, y : ndarray
    input_delay : float
        Nominal known delay (s).
    t0 : float
        Time of the first sample.
    """

    plant: LtiPlant
    h: float
    u: np.ndarray
    y: np.ndarray
    input_delay: float = 0.0
    t0: float = 0.0
    _O: dict = field(default_factory=dict, repr=False)

    @property
    def n(self) -> int:
        return int(self.u.size)

    def base_effects(self) -> list:
        return [DeadTime(self.input_delay)] if self.input_delay > 0 else []

    def free(self, plant: LtiPlant) -> np.ndarray:
        key = (plant.num, plant.den)
        if key not in self._O:
            Phi = discretize(plant, self.h).Phi
            self._O[key] = free_response(Phi, plant.C, self.n)
        return self._O[key]


def _x0_fit(O: np.ndarray, target: np.ndarray, mask=None) -> np.ndarray:
    if mask is not None:
        O, target = O[mask], target[mask]
    x0, *_ = np.linalg.lstsq(O, target, rcond=None)
    return x0


def predict(seg: Segment, effects=(), lost=None) -> np.ndarray:
    """Free-run output of nominal plant + ``effects`` on ``seg``, ``x0`` fitted.

    Parameters
    ----------
    seg : Segment
    effects : sequence of Effect
        Added to the nominal model (its input delay included automatically).
    lost : ndarray of bool, optional
        Loss mask for a packet-loss effect.
    """
    effects = seg.base_effects() + list(effects)
    st = split_stages(effects)
    u_init = float(seg.u[0])
    offset = sum(e.offset for e in st["output"] if isinstance(e, SensorOffset))
    mask = None
    for e in st["output"]:
        if isinstance(e, OutputSaturation):
            mask = (seg.y > e.y_min) & (seg.y < e.y_max)
            if mask.sum() < 4:
                mask = None
    if st["force"]:
        lin = [e for e in effects if e.stage != "force"]
        p = augmented_plant(seg.plant, lin)
        r = sampled_response(seg.plant, seg.h, seg.u, [e for e in lin if e.stage != "output"], lost=lost,
                             u_init=u_init, O=seg.free(p))
        x0 = _x0_fit(r.O, seg.y - offset - r.y_forced, mask)
        run = simulate(seg.plant, seg.h, seg.u, [e for e in effects if e.stage != "output"], x0=x0, u_init=u_init)
        return apply_outputs(effects, run.y)
    p = augmented_plant(seg.plant, effects)
    r = sampled_response(seg.plant, seg.h, seg.u, [e for e in effects if e.stage != "output"], lost=lost,
                         u_init=u_init, O=seg.free(p))
    x0 = _x0_fit(r.O, seg.y - offset - r.y_forced, mask)
    return apply_outputs(effects, r.output(x0))
