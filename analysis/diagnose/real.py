"""The measured data sets (in the package, ``data/real/``) and their nominal models.

Every record ships with the package (each folder keeps its README: source,
licence, citation, physics); nothing here reads outside it. A data set's
nominal model is its ``model.toml`` where the data's authors give one, else
an output-error fit (:func:`fit_output_error`): a continuous-time transfer
function of the stated order whose *free-run simulation* error on the
estimation record is least squares (the same simulation the diagnosis uses,
``x0`` fitted). Poles are parametrised as stable pairs
``s^2 + 2 zeta w s + w^2`` (``w, zeta > 0`` through logs) and an optional
real pole ``s + p``; the numerator is free. The fitted coefficients are
stored in :data:`REAL_DATASETS` so the diagnosis does not refit them.

:func:`real_rows` diagnoses every data set against its nominal model and
:func:`real_table` renders the README's table from those rows::

    python -m jitterloop.analysis.diagnose.real          # the Markdown table
    python -m jitterloop.analysis.diagnose.real --json   # the rows
    python -m jitterloop.analysis.diagnose.real dryer --skip state_nonlinearity  # one data set, fewer candidates
"""

from __future__ import annotations

import argparse
import json
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from jitterloop.plant.lti import LtiPlant

from jitterloop.analysis.diagnose.data import Dataset, NominalModel, load_csv, load_model
from jitterloop.analysis.diagnose.simulation import Segment, fit_percent, predict

__all__ = ["RealDataset", "REAL_DATASETS", "REAL_ROOT", "fit_output_error", "fit_modal_frf", "real_row", "real_rows", "real_table", "verdict"]

#: The copies inside the package (``analysis/diagnose/data/real/``, each with its README: source, citation).
REAL_ROOT = Path(__file__).resolve().parent / "data" / "real"


@dataclass(frozen=True)
class RealDataset:
    """A measured record and its nominal model.

    Attributes
    ----------
    name : str
    est, val : str
        Paths relative to :data:`REAL_ROOT`: the record the nominal model was
        fitted on and the record the diagnosis runs on (``.csv`` or ``.csv.gz``).
    pairs, real_pole : int, bool
        Structure of the output-error fit (``pairs = 0`` with a ``model_file``).
    num, den : tuple
        The stored output-error model (:func:`fit_output_error` on ``est``);
        empty with a ``model_file``.
    note : str
        How the model was obtained and what fit it reaches.
    model_file : str
        The data's own ``model.toml`` (relative to :data:`REAL_ROOT`), or ``""``.
        Its ``[operating_point]`` ``u0``, ``y0`` (the model's deviation
        variables) are subtracted from the record.
    drop_delay : bool
        Use ``model_file`` without its ``input_delay`` (the dryer's dead time
        then has to be found by the diagnosis).
    window : tuple
        ``(start, stop)`` samples of ``val`` the diagnosis runs on (``()``: all).
    physics : str
        The physics the data's authors document.
    right : tuple of str
        The effects of the vocabulary that name that physics (``("none",)``
        for a linear record).
    near : tuple of str
        Effects with the documented nonlinearity's shape at another point of
        the loop (a saturation at the input for a saturating nonlinearity
        between two filters).
    reference : str
        The published or physically derived parameter values.
    """

    name: str
    est: str
    val: str
    pairs: int
    real_pole: bool
    num: tuple
    den: tuple
    note: str
    model_file: str = ""
    drop_delay: bool = False
    window: tuple = ()
    physics: str = ""
    right: tuple = ()
    reference: str = ""
    near: tuple = ()

    def operating_point(self) -> tuple[float, float]:
        """``(u0, y0)`` of the model file's ``[operating_point]`` (zeros without one)."""
        if not self.model_file:
            return 0.0, 0.0
        with (REAL_ROOT / self.model_file).open("rb") as fh:
            op = tomllib.load(fh).get("operating_point", {})
        return float(op.get("u0", 0.0)), float(op.get("y0", 0.0))

    def model(self) -> NominalModel:
        """The nominal model: ``model_file`` (without its delay when ``drop_delay``) or the stored fit."""
        if self.model_file:
            m = load_model(REAL_ROOT / self.model_file)
            return replace(m, input_delay=0.0, source=f"{m.source} (input_delay dropped)") if self.drop_delay else m
        return NominalModel(LtiPlant(self.num, self.den), 0.0, f"real:{self.name}")

    def load(self, which: str = "val", root: Path | None = None) -> Dataset:
        """The record (``"val"``: the diagnosed one, in the model's variables, windowed; ``"est"``: as stored)."""
        root = REAL_ROOT if root is None else Path(root)
        d = load_csv(root / (self.val if which == "val" else self.est))
        u0, y0 = self.operating_point()
        if u0 or y0:
            d = Dataset(d.t, d.u - u0, d.y - y0, d.r, d.h, d.source)
        if which == "val" and self.window:
            d = d.segment(*self.window)
        return d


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
                     seed: int = 0, starts: int = 6, w_start=None) -> tuple[tuple, tuple, float]:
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
    w_start : sequence of float, optional
        Natural frequencies (rad/s) to start the pairs at (e.g. the peaks of
        a measured frequency response), each start within +-5 % of them with
        damping ratios 0.01-0.1; default: spread around ``w0``.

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
            if w_start is not None:
                th += [np.log(w_start[j] * np.exp(rng.uniform(-0.05, 0.05))), np.log(rng.uniform(0.01, 0.1))]
                continue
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


def fit_modal_frf(f_hz, G, modes: int, feed_hz: float = 60.0) -> tuple[tuple, tuple, float]:
    """Least-squares modal fit to a measured frequency response (the F-16's nominal model).

    ``G(s) = sum_i (r_i s + q_i) / (s^2 + 2 zeta_i w_i s + w_i^2) + D p / (s + p)``:
    ``modes`` lightly damped modes started at the ``modes`` highest peaks of
    ``|G|``, residues started by linear least squares with those poles, then
    all refined on the relative complex error (weighted by
    ``1 / max(|G|, 0.2 max|G|)`` so the peaks do not swamp the rest). An
    acceleration responds to a force without lag; ``D p / (s + p)`` with
    ``p = 2 pi feed_hz`` stands for that feedthrough in a strictly proper model.

    Returns
    -------
    num, den : tuple of float
    err : float
        ``||G_model - G|| / ||G||`` over the measured lines.
    """
    from scipy.signal import find_peaks

    w = 2 * np.pi * np.asarray(f_hz, float)
    G = np.asarray(G, complex)
    s = 1j * w
    pfeed = 2 * np.pi * feed_hz
    pk, _ = find_peaks(np.abs(G))
    top = np.sort(pk[np.argsort(np.abs(G[pk]))[::-1][:modes]])

    def response(th):
        out = th[-1] * pfeed / (s + pfeed)
        for i in range(modes):
            wn, z, r, q = np.exp(th[4 * i]), np.exp(th[4 * i + 1]), th[4 * i + 2], th[4 * i + 3]
            out = out + (r * s + q) / (s * s + 2 * z * wn * s + wn * wn)
        return out

    cols = []
    for i in top:
        d = s * s + 2 * 0.02 * w[i] * s + w[i] ** 2
        cols += [s / d, 1 / d]
    A = np.array(cols + [pfeed / (s + pfeed)]).T
    x, *_ = np.linalg.lstsq(np.r_[A.real, A.imag], np.r_[G.real, G.imag], rcond=None)
    th0 = []
    for k, i in enumerate(top):
        th0 += [np.log(w[i]), np.log(0.02), x[2 * k], x[2 * k + 1]]
    weight = np.maximum(np.abs(G), 0.2 * np.abs(G).max())

    def residual(th):
        e = (response(th) - G) / weight
        return np.r_[e.real, e.imag]

    th = least_squares(residual, np.array(th0 + [x[-1]]), x_scale="jac", max_nfev=3000).x
    num, den = np.array([th[-1] * pfeed]), np.array([1.0, pfeed])
    for i in range(modes):
        wn, z, r, q = np.exp(th[4 * i]), np.exp(th[4 * i + 1]), th[4 * i + 2], th[4 * i + 3]
        pair = [1.0, 2 * z * wn, wn * wn]
        num = np.polyadd(np.polymul(num, pair), np.polymul([r, q], den))
        den = np.polymul(den, pair)
    p = LtiPlant(tuple(np.trim_zeros(num, "f")), tuple(den))
    return p.num, p.den, float(np.linalg.norm(response(th) - G) / np.linalg.norm(G))


REAL_DATASETS: dict[str, RealDataset] = {
    d.name: d
    for d in (
        RealDataset(
            "cascaded_tanks", "cascaded_tanks/cascaded_tanks_est.csv", "cascaded_tanks/cascaded_tanks_val.csv",
            1, True,
            (-0.00254588, 0.000649165, 4.42653e-08), (1.0, 0.0313804, 0.000137934, 1.89032e-08),
            "third order (one pole pair + one real pole), output-error fit on the estimation record: "
            "fit 76.8 % there, 71.4 % on the validation record",
            physics="square-root outflow (gain changes with the level); overflow of the lower tank, seen as a "
                    "hard output saturation at 10 V",
            right=("output_saturation", "static_output_nonlinearity"),
            reference="overflow at y = 10 V",
        ),
        RealDataset(
            "buck_converter", "buck_converter/buck_id_tuy.csv", "buck_converter/buck_valid_tuy.csv",
            1, False,
            (-41700.8, 1029630.0), (1.0, 4754.18, 180282.0),
            "second order output-error fit on buck_id: fit 66.8 % there, 54.5 % on buck_valid; t in seconds "
            "(h = 1e-5 s)",
            physics="output quantisation in 0.2 V steps; mild operating-point dependence",
            right=("quantization",),
            reference="quantisation step 0.2 V",
        ),
        RealDataset(
            "robot_arm", "daisy_robot_arm/robot_arm.csv", "daisy_robot_arm/robot_arm.csv",
            2, False,
            (-0.0505503, -0.124454, 0.00592012, 0.00293907), (1.0, 0.0112538, 0.768508, 0.00337871, 0.0854117),
            "fourth order (two lightly damped pole pairs), output-error fit on the first half: fit 88.8 % "
            "there, 88.4 % on the second half; t is the sample index (h = 1)",
            physics="none known: close to linear (the negative control)",
            right=("none",),
            reference="-",
        ),
        RealDataset(
            "ball_beam", "daisy_ball_beam/ballbeam_tuy.csv", "daisy_ball_beam/ballbeam_tuy.csv",
            1, False,
            (-0.110951, 0.788401), (1.0, 2.19508e-12, 6.22288e-05),
            "second order output-error fit on the first half: it converges to a near double integrator "
            "(poles at +-0.008j rad/s), fit 46.1 % there and -7.3 % on the second half: the plant is open-loop "
            "unstable and was run under feedback, so a free-run simulation from the recorded angle drifts",
            physics="open-loop unstable, recorded under feedback; small angles, mostly linear",
            right=("none",),
            reference="-",
        ),
        RealDataset(
            "dryer", "daisy_dryer/dryer.csv", "daisy_dryer/dryer.csv", 0, False, (), (),
            "the data's model.toml (second-order output-error fit on samples 1-500, 85.8 % on 501-1000) "
            "WITHOUT its input_delay of 0.16 s, in the model's deviation variables u - u0, y - y0",
            model_file="daisy_dryer/model.toml", drop_delay=True,
            physics="transport delay heater -> thermocouple: dead time of 2 samples beyond the zero-order hold",
            right=("dead_time", "variable_delay"),
            reference="dead time 0.16 s (2 samples of 0.08 s)",
        ),
        RealDataset(
            "dryer_with_delay", "daisy_dryer/dryer.csv", "daisy_dryer/dryer.csv", 0, False, (), (),
            "the data's model.toml as given (output-error fit, its 0.16 s input delay included; 85.8 % on samples "
            "501-1000), in deviation variables",
            model_file="daisy_dryer/model.toml",
            physics="the same record; the model already holds the dead time (nothing left but quantisation "
                    "0.00244, small against the output's spread 0.82)",
            right=("none",),
            reference="-",
        ),
        RealDataset(
            "coupled_drives", "coupled_electric_drives/ced_prbs1.csv", "coupled_electric_drives/ced_prbs1.csv",
            0, False, (), (),
            "the data's model.toml: the linear block G of the Wiener model y = |G u| (fitted on samples "
            "1-400 with the |.| known; |G u| fits 75.2 % on 401-500, G u -261 %)",
            model_file="coupled_electric_drives/model.toml",
            physics="sign-blind pulse counter: y = |pulley speed| (a static |.| after the linear dynamics); "
                    "a filter after it; amplitude-dependent gain",
            right=("absolute_output",),
            reference="fold at level 0 (|speed|)",
        ),
        RealDataset(
            "wiener_hammerstein", "wiener_hammerstein/wh_test.csv.gz", "wiener_hammerstein/wh_test.csv.gz",
            0, False, (), (),
            "the data's model.toml: continuous-time output-error fit (6 poles, 2 zeros) on the estimation part "
            "(benchmark samples 1-100000, not shipped); 76.5 % on the test part",
            model_file="wiener_hammerstein/model.toml",
            window=(5000, 9000),
            physics="a static (diode) nonlinearity between two linear filters (Wiener-Hammerstein)",
            right=(),
            near=("saturation", "output_saturation", "static_output_nonlinearity"),
            reference="no single-block term of the vocabulary: a filter follows the nonlinearity",
        ),
        RealDataset(
            "f16_gvt", "f16_gvt/frf_level1.csv", "f16_gvt/f16_level7_tuy.csv.gz", 4, True,
            (3.2084242837136587, -3.637085719316305, 21728.48096782325, -26320.05845526774, 50325247.66157827,
             -54411873.85507709, 47224271239.25701, -32833233055.316956, 14942156868243.508),
            (1.0, 379.6011713846409, 9209.634455513205, 3116786.5621183403, 29975071.822604626,
             9087609794.918106, 41026637251.03755, 11168012021374.174, 19895638253807.84, 4861046794225234.0),
            "modal fit (fit_modal_frf, 4 modes at 5.19, 6.61, 7.32, 9.17 Hz plus a 60 Hz lag standing for the "
            "acceleration's feedthrough) to the level-1 FRF, the authors' nonparametric nominal model: "
            "FRF error 18 %; free-run fit 82.1 % on level 1 and -52.4 % on level 7 (periods 2-9). A "
            "higher order does not survive the polynomial realisation (coefficients beyond 1e21); the "
            "random-start output-error fit diverges on these lightly damped modes",
            window=(8192, 12288),
            physics="clearance and friction in the wing-payload joint: torsion mode 7.32 -> 7.23 Hz and "
                    "much higher damping at level 7 (amplitude-dependent stiffness and damping)",
            right=("state_nonlinearity", "backlash", "coulomb_friction", "asymmetric_friction"),
            reference="softening (k3 < 0) and extra damping (c3 > 0); torsion 1.3 % lower at level 7",
        ),
    )
}


def _effects_of(d) -> list[dict]:
    """The answer as ``[{"effect", "parameters"}, ...]`` (a composition's list where the result has one)."""
    out = d.to_dict()
    if isinstance(out.get("effects"), list) and out["effects"]:
        return [{"effect": e["effect"], "parameters": dict(e.get("parameters", {}))} for e in out["effects"]]
    return [] if d.effect == "none" else [{"effect": d.effect, "parameters": dict(d.parameters)}]


def verdict(r: RealDataset, d) -> str:
    """How the answer stands against the documented physics.

    ``"right"``: the tool names the documented physics (``none`` on a linear
    record); ``"near"``: the documented nonlinearity's shape at another
    point of the loop (:attr:`RealDataset.near`); ``"unexplained"``: ``none``,
    and it says structure remains unexplained; ``"other, rest unexplained"``:
    another effect improves the fit, and it says what remains is unexplained;
    ``"wrong"``: a confident answer that is not the documented physics, or
    ``none`` without saying so.
    """
    names = [e["effect"] for e in _effects_of(d)] or ["none"]
    if names[0] in r.right or (names == ["none"] and r.right == ("none",)):
        return "right"
    if names[0] in r.near:
        return "near"
    if not d.unexplained:
        return "wrong"
    return "unexplained" if names == ["none"] else "other, rest unexplained"


def real_row(name: str, d, data_len: int, seconds: float = float("nan"), cpu_seconds: float = float("nan")) -> dict:
    """One row of :func:`real_rows` from the diagnosis ``d`` of data set ``name``."""
    r = REAL_DATASETS[name]
    return {
        "name": name, "samples": int(data_len), "physics": r.physics, "effects": _effects_of(d),
        "reference": r.reference, "fit_before": float(d.fit_before), "fit_after": float(d.fit_after),
        "unexplained": bool(d.unexplained),
        "missing": [t["term"] for t in (d.unexplained or {}).get("terms", [])],
        "verdict": verdict(r, d), "seconds": float(seconds), "cpu_seconds": float(cpu_seconds),
    }


def real_rows(names=None, candidates=None) -> list[dict]:
    """Diagnose every data set (or ``names``) against its nominal model.

    Returns
    -------
    list of dict
        Per data set (:func:`real_row`): ``name``, ``samples``, ``physics``,
        ``effects`` (what the tool names), ``reference`` (published or derived
        values), ``fit_before``, ``fit_after`` (held out), ``unexplained``,
        ``missing`` (its FROLS terms), ``verdict`` (:func:`verdict`),
        ``seconds`` (wall) and ``cpu_seconds`` (this process: the machine may
        be shared).
    """
    from jitterloop.analysis.diagnose.core import DEFAULT_CANDIDATES, diagnose

    rows = []
    for name in (names or REAL_DATASETS):
        r = REAL_DATASETS[name]
        data, model = r.load(), r.model()
        t0, c0 = time.perf_counter(), time.process_time()
        d = diagnose(data, model, candidates or DEFAULT_CANDIDATES)
        rows.append(real_row(name, d, len(data), time.perf_counter() - t0, time.process_time() - c0))
    return rows


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def real_table(rows=None) -> str:
    """The README's Markdown table of :func:`real_rows` (computed when ``rows`` is not given)."""
    rows = real_rows() if rows is None else rows
    lines = ["| data (samples) | documented physics | what the tool names | parameters vs published / derived | "
             "held-out fit before -> after | verdict | s (CPU) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for w in rows:
        named = "; ".join(f"`{e['effect']}`" for e in w["effects"]) or "`none`"
        if w["unexplained"]:
            named += " + unexplained" + (f" (missing: {', '.join(w['missing'])})" if w["missing"] else "")
        params = "; ".join(", ".join(f"{k} = {_fmt(v)}" for k, v in e["parameters"].items()) for e in w["effects"])
        cells = [f"{w['name']} ({w['samples']})", w["physics"], named, f"{params or '-'} vs {w['reference']}",
                 f"{w['fit_before']:.1f} -> {w['fit_after']:.1f} %", w["verdict"],
                 f"{w['seconds']:.0f} ({w['cpu_seconds']:.0f})"]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """``python -m jitterloop.analysis.diagnose.real [NAME ...] [--json]``: regenerate the table."""
    p = argparse.ArgumentParser(prog="python -m jitterloop.analysis.diagnose.real", description=main.__doc__)
    p.add_argument("names", nargs="*", choices=[[], *REAL_DATASETS], metavar="NAME",
                   help=f"data sets (default all: {', '.join(REAL_DATASETS)})")
    p.add_argument("--json", action="store_true", help="print the rows as JSON instead of the table")
    p.add_argument("--skip", default="", metavar="EFFECT,...",
                   help="candidates to leave out (e.g. the slow coulomb_friction,asymmetric_friction,state_nonlinearity)")
    args = p.parse_args(argv)
    from jitterloop.analysis.diagnose.core import DEFAULT_CANDIDATES

    skip = {s for s in args.skip.split(",") if s}
    unknown = sorted(skip - set(DEFAULT_CANDIDATES))
    if unknown:
        p.error(f"--skip: unknown effect(s) {', '.join(unknown)}; valid: {', '.join(DEFAULT_CANDIDATES)}")
    rows = real_rows(args.names or None, [c for c in DEFAULT_CANDIDATES if c not in skip])
    print(json.dumps(rows, indent=2) if args.json else real_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
