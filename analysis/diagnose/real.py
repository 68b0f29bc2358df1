"""The measured data sets (copied from ``shared/data/real`` into ``data/real/``) and their nominal linear models.

Each nominal model is an output-error fit (:func:`fit_output_error`): a
continuous-time transfer function of the stated order whose *free-run
simulation* error on the estimation record is least squares (the same
simulation the diagnosis uses, ``x0`` fitted). Poles are parametrised as
stable pairs ``s^2 + 2 zeta w s + w^2`` (``w, zeta > 0`` through logs) and
an optional real pole ``s + p``; the numerator is free. The coefficients are
stored in :data:`REAL_DATASETS` so the diagnosis does not refit them; a test
refits and checks it gets the same fit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from jitterloop.plant.lti import LtiPlant

from jitterloop.analysis.diagnose.data import Dataset, NominalModel, load_csv
from jitterloop.analysis.diagnose.simulation import Segment, fit_percent, predict

__all__ = ["RealDataset", "REAL_DATASETS", "REAL_ROOT", "fit_output_error"]

#: The copies inside the package (``analysis/diagnose/data/real/``, each with its README: source, citation).
REAL_ROOT = Path(__file__).resolve().parent / "data" / "real"


@dataclass(frozen=True)
class RealDataset:
    """A measured record, its validation record and its nominal model.

    Attributes
    ----------
    name : str
    est, val : str
        Paths relative to :data:`REAL_ROOT` (estimation, validation CSVs).
    pairs, real_pole : int, bool
        Model structure of the output-error fit.
    num, den : tuple
        The stored nominal model (from :func:`fit_output_error` on ``est``).
    note : str
        How the model was obtained and what to expect.
    """

    name: str
    est: str
    val: str
    pairs: int
    real_pole: bool
    num: tuple
    den: tuple
    note: str

    def model(self) -> NominalModel:
        return NominalModel(LtiPlant(self.num, self.den), 0.0, f"real:{self.name}")

    def load(self, which: str = "val", root: Path | None = None) -> Dataset:
        root = REAL_ROOT if root is None else Path(root)
        return load_csv(root / (self.val if which == "val" else self.est))


def _tf(theta, pairs: int, real_pole: bool):
    den = np.array([1.0])
    i = 0
    for _ in range(pairs):
        w, z = np.exp(theta[i]), np.exp(theta[i + 1])
        den = np.polymul(den, [1.0, 2 * z * w, w * w])
        i += 2
    if real_pole:
        den = np.polymul(den, [1.0, np.exp(theta[i])])
        i += 1
    num = np.asarray(theta[i:], float)
    return num, den


def fit_output_error(data: Dataset, pairs: int, real_pole: bool, w0: float, n_num: int | None = None,
                     seed: int = 0, starts: int = 6) -> tuple[tuple, tuple, float]:
    """Least-squares output-error fit of a continuous-time model to ``data``.

    Parameters
    ----------
    data : Dataset
    pairs : int
        Number of second-order pole pairs.
    real_pole : bool
        One extra real pole.
    w0 : float
        Typical natural frequency (rad/s) to spread the starting points around.
    n_num : int, optional
        Numerator coefficients (default: order, i.e. degree order - 1).
    seed, starts : int
        Random multi-start (deterministic).

    Returns
    -------
    num, den : tuple of float
    fit : float
        Free-run fit (%) on ``data``.
    """
    order = 2 * pairs + int(real_pole)
    n_num = order if n_num is None else n_num
    rng = np.random.default_rng(seed)
    seg = Segment(LtiPlant((1.0,), (1.0, 1.0)), data.h, data.u, data.y)
    y = data.y

    def residual(theta):
        num, den = _tf(theta, pairs, real_pole)
        if np.allclose(num, 0):
            return y - y.mean()
        try:
            p = LtiPlant(tuple(num), tuple(den))
        except ValueError:
            return np.full(y.size, 1e3)
        s = Segment(p, data.h, data.u, data.y)
        r = y - predict(s)
        return r if np.all(np.isfinite(r)) else np.full(y.size, 1e3)

    best = None
    for k in range(starts):
        th = []
        for j in range(pairs):
            th += [np.log(w0 * np.exp(rng.uniform(-1.5, 1.5)) * (j + 1)), np.log(rng.uniform(0.05, 0.8))]
        if real_pole:
            th += [np.log(w0 * np.exp(rng.uniform(-1.5, 1.5)))]
        num0, den0 = _tf(np.array(th + [0.0] * n_num), pairs, real_pole)
        # numerator start: match the static gain of the data roughly
        g = np.polyfit(data.u - data.u.mean(), y - y.mean(), 1)[0]
        th += [0.0] * (n_num - 1) + [g * den0[-1]]
        out = least_squares(residual, np.array(th), x_scale="jac", max_nfev=400)
        if best is None or out.cost < best.cost:
            best = out
    num, den = _tf(best.x, pairs, real_pole)
    p = LtiPlant(tuple(num), tuple(den))
    del seg
    return p.num, p.den, fit_percent(y, predict(Segment(p, data.h, data.u, data.y)))


REAL_DATASETS: dict[str, RealDataset] = {
    d.name: d
    for d in (
        RealDataset(
            "cascaded_tanks", "cascaded_tanks/cascaded_tanks_est.csv", "cascaded_tanks/cascaded_tanks_val.csv",
            1, True,
            (-0.00254588, 0.000649165, 4.42653e-08), (1.0, 0.0313804, 0.000137934, 1.89032e-08),
            "third order (one pole pair + one real pole), output-error fit on the estimation record: "
            "fit 76.8 % there, 71.4 % on the validation record",
        ),
        RealDataset(
            "buck_converter", "buck_converter/buck_id_tuy.csv", "buck_converter/buck_valid_tuy.csv",
            1, False,
            (-41700.8, 1029630.0), (1.0, 4754.18, 180282.0),
            "second order output-error fit on buck_id: fit 66.8 % there, 54.5 % on buck_valid; t in seconds "
            "(h = 1e-5 s)",
        ),
        RealDataset(
            "robot_arm", "daisy_robot_arm/robot_arm.csv", "daisy_robot_arm/robot_arm.csv",
            2, False,
            (-0.0505503, -0.124454, 0.00592012, 0.00293907), (1.0, 0.0112538, 0.768508, 0.00337871, 0.0854117),
            "fourth order (two lightly damped pole pairs), output-error fit on the first half: fit 88.8 % "
            "there, 88.4 % on the second half; t is the sample index (h = 1)",
        ),
        RealDataset(
            "ball_beam", "daisy_ball_beam/ballbeam_tuy.csv", "daisy_ball_beam/ballbeam_tuy.csv",
            1, False,
            (-0.110951, 0.788401), (1.0, 2.19508e-12, 6.22288e-05),
            "second order output-error fit on the first half: it converges to a near double integrator "
            "(poles at +-0.008j rad/s), fit 46.1 % there and -7.3 % on the second half: the plant is open-loop "
            "unstable and was run under feedback, so a free-run simulation from the recorded angle drifts",
        ),
    )
}
