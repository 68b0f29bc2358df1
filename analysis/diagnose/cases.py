"""Seeded generator of concealed-effect data sets (``jitterloop make-cases``).

Each case is a plant of :data:`PLANTS`, run open loop (random steps) or
closed loop (a discrete PI controller on a square-wave reference, with a
small dither), with one effect of the vocabulary (or none) and measurement
noise. The effect's size is set by bisection so that its own contribution
to the output, the RMS of ``y_effect - y_nominal``, is a drawn fraction (3-10 %)
of the output's spread; the noise standard deviation is drawn at 0.7-1.3
times that contribution. The nominal model then fits about 80-98 %: the
effect is there but not visible by eye. ``none`` cases carry white or
coloured (AR(1), pole 0.9) noise only.

Everything is a function of ``(effect, plant, loop, seed)``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jitterloop.plant.effects import EffectStepper, make_effect, simulate_sampled
from jitterloop.plant.lti import LtiPlant

from jitterloop.analysis.diagnose.effects import registered
from jitterloop.analysis.diagnose.data import Dataset, NominalModel, dataset_from_arrays
from jitterloop.analysis.diagnose.simulation import fit_percent

__all__ = ["PLANTS", "CASE_EFFECTS", "Case", "generate_case", "make_cases", "write_case"]

#: name -> (num, den, h, PI gains (kp, ki))
PLANTS: dict[str, tuple[tuple, tuple, float, tuple[float, float]]] = {
    "first": ((0.05,), (1.0, 0.05), 2.8, (1.5, 0.08)),
    "second": ((1.5,), (1.0, 0.5, 1.5), 0.33, (0.3, 0.4)),
    "motor": ((2.0,), (0.5, 1.0), 0.05, (0.8, 2.0)),
}

#: Effects the generator conceals (the vocabulary of the issue) plus ``none``.
CASE_EFFECTS: tuple[str, ...] = (
    "none", "variable_delay", "dead_time", "saturation", "dead_zone", "backlash", "coulomb_friction",
    "quantization", "actuator_lag", "gain_mismatch", "sensor_offset", "packet_loss",
)

N_SAMPLES = 1200


@dataclass(frozen=True)
class Case:
    """One generated data set with its truth.

    Attributes
    ----------
    name : str
    effect : str
    parameters : dict
        True parameters of the concealed effect.
    plant, loop : str
    seed : int
    data : Dataset
    model : NominalModel
    noise_std : float
    noise : str
        ``"white"`` or ``"coloured"``.
    nominal_fit : float
        Fit % of the noise-free nominal simulation to the measured output.
    """

    name: str
    effect: str
    parameters: dict
    plant: str
    loop: str
    seed: int
    data: Dataset
    model: NominalModel
    noise_std: float
    noise: str
    nominal_fit: float


def _params(effect: str, m: float, h: float, su: float, sy: float, sign: float) -> dict:
    return registered(effect).case_parameters(m, h, su, sy, sign)


def _reference(n: int, h: float, tau_p: float, rng) -> np.ndarray:
    period = max(8, int(round(6 * tau_p / h)))
    levels = rng.uniform(-1.0, 1.0, size=n // period + 2)
    return np.repeat(levels, period)[:n]


def _open_input(n: int, h: float, tau_p: float, rng) -> np.ndarray:
    hold = max(2.0, tau_p / (2 * h))
    change = rng.random(n) < 1.0 / hold
    change[0] = True
    levels = rng.normal(0.0, 1.0, size=int(change.sum()))
    return levels[np.cumsum(change) - 1]


def _run(plant: LtiPlant, h: float, effects, loop: str, u_open, ref, gains, noise, seed) -> tuple:
    st = EffectStepper(plant, h, effects, seed=seed)
    n = ref.size
    y = np.empty(n)
    u = np.empty(n)
    kp, ki = gains
    integ = 0.0
    dither = np.random.default_rng(seed + 7).normal(0.0, 0.15, size=n)
    for k in range(n):
        y[k] = st.measure(noise[k])
        if loop == "open":
            u[k] = u_open[k]
        else:
            e = ref[k] - y[k]
            integ += ki * h * e
            u[k] = kp * e + integ + dither[k]
        st.command(u[k])
    return u, y


def _noise(n: int, std: float, coloured: bool, rng) -> np.ndarray:
    w = rng.normal(0.0, 1.0, size=n)
    if coloured:
        from scipy.signal import lfilter

        w = lfilter([np.sqrt(1 - 0.81)], [1.0, -0.9], w)
    return std * w


def generate_case(effect: str, plant: str = "first", loop: str = "open", seed: int = 0,
                  n_samples: int = N_SAMPLES, coloured: bool | None = None) -> Case:
    """Build one concealed-effect case (deterministic in its arguments)."""
    if plant not in PLANTS:
        raise ValueError(f"unknown plant {plant!r}; valid plants: {', '.join(PLANTS)}")
    if loop not in ("open", "closed"):
        raise ValueError(f"unknown loop {loop!r}; valid: open, closed")
    if effect not in CASE_EFFECTS:
        raise ValueError(f"unknown effect {effect!r}; valid effects: {', '.join(CASE_EFFECTS)}")
    num, den, h, gains = PLANTS[plant]
    p = LtiPlant(num, den)
    key = CASE_EFFECTS.index(effect) * 1000 + list(PLANTS).index(plant) * 100 + (loop == "closed") * 10
    rng = np.random.default_rng([seed, key])
    tau_p = float(np.max(1.0 / np.abs(np.real(np.roots(den)))))
    u_open = _open_input(n_samples, h, tau_p, rng)
    ref = _reference(n_samples, h, tau_p, rng)
    sign = float(rng.choice([-1.0, 1.0]))
    target = rng.uniform(0.03, 0.10)
    zeros = np.zeros(n_samples)
    sim_seed = int(rng.integers(2**31))
    u0, y0 = _run(p, h, [], loop, u_open, ref, gains, zeros, sim_seed)
    su, sy = float(np.std(u0)), float(np.std(y0))
    if coloured is None:
        coloured = bool(rng.random() < 0.5) if effect == "none" else False
    if effect == "none":
        params: dict = {}
        contrib = target * sy
        effects: list = []
    else:
        def contribution(m):
            # what the nominal free run from the recorded input misses: the concealed quantity
            prm = _params(effect, m, h, su, sy, sign)
            u1, y1 = _run(p, h, [make_effect(effect, **prm)], loop, u_open, ref, gains, zeros, sim_seed)
            y_nom = simulate_sampled(p, h, u1)
            if not np.all(np.isfinite(y1)) or np.max(np.abs(y1)) > 20 * (np.max(np.abs(y0)) + 1e-12):
                return float("inf"), prm  # the loop went unstable: too big
            return float(np.sqrt(np.mean((y1 - y_nom) ** 2))), prm

        lo, hi = 0.0, 1.0
        c_hi, prm = contribution(hi)
        if c_hi > target * sy:
            for _ in range(8):
                mid = 0.5 * (lo + hi)
                c, _ = contribution(mid)
                lo, hi = (mid, hi) if c < target * sy else (lo, mid)
            contrib, prm = contribution(hi)
        else:
            contrib = c_hi
        params = prm
        effects = [make_effect(effect, **params)]
    noise_std = float(contrib * rng.uniform(0.7, 1.3))
    noise = _noise(n_samples, noise_std, coloured, rng)
    u, y = _run(p, h, effects, loop, u_open, ref, gains, noise, sim_seed)
    t = h * np.arange(n_samples)
    data = dataset_from_arrays(t, u, y, None if loop == "open" else ref, source=f"case {effect}-{plant}-{loop}-{seed}")
    from jitterloop.analysis.diagnose.simulation import Segment, predict

    nominal_fit = fit_percent(y, predict(Segment(p, h, u, y)))
    name = f"{effect}-{plant}-{loop}-s{seed}"
    return Case(name, effect, params, plant, loop, seed, data, NominalModel(p, 0.0, "generator"), noise_std,
                "coloured" if coloured else "white", nominal_fit)


def write_case(case: Case, folder) -> Path:
    """Write ``data.csv``, ``model.toml`` and ``truth.json`` under ``folder/case.name``."""
    d = Path(folder) / case.name
    d.mkdir(parents=True, exist_ok=True)
    cols = [case.data.t, case.data.u, case.data.y] + ([case.data.r] if case.data.r is not None else [])
    header = "t,u,y" + (",r" if case.data.r is not None else "")
    np.savetxt(d / "data.csv", np.column_stack(cols), delimiter=",", header=header, comments="", fmt="%.10g")
    p = case.model.plant
    (d / "model.toml").write_text(
        "# nominal model of the generator's plant (the concealed effect is not in it)\n[plant]\n"
        f"num = {list(p.num)}\nden = {list(p.den)}\ninput_delay = 0.0\n"
    )
    truth = {"effect": case.effect, "parameters": case.parameters, "plant": case.plant, "loop": case.loop,
             "seed": case.seed, "noise_std": case.noise_std, "noise": case.noise, "nominal_fit": case.nominal_fit}
    (d / "truth.json").write_text(json.dumps(truth, indent=2))
    return d


def make_cases(folder, seeds=(0,), effects=CASE_EFFECTS, plants=tuple(PLANTS), loops=("open", "closed"),
               progress=None) -> list[Path]:
    """Generate and write every combination; returns the case folders."""
    out = []
    for seed in seeds:
        for effect in effects:
            for plant in plants:
                for loop in loops:
                    out.append(write_case(generate_case(effect, plant, loop, seed), folder))
                    if progress is not None:
                        progress(out[-1].name)
    return out
