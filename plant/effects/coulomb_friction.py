"""Coulomb friction at the plant input, with stick-slip, integrated exactly.

What it models: a force ``-fc sign(v)`` added to the input, ``v`` the
velocity: the output itself for a first-order velocity plant
(``velocity="output"``), or ``dy/dt = C A x`` for a position plant of
relative degree two or more (``velocity="derivative"``). At ``v = 0`` the
friction takes any value in ``[-fc, fc]`` (Filippov's set-valued law): the
body sticks while the rest of the input force, ``f = u + c_v A x / c_v B``
in input units, stays within ``fc``, and breaks away in the direction of
``f`` when it leaves it. What it omits: stiction above the sliding level
(Stribeck), viscous friction beyond the plant's own damping, and velocity
reversals shorter than a sub-step (see the method).

Method (exact event-driven hybrid integration): between input events the
input is constant and, in each mode, the flow is linear time-invariant:

- slipping with ``s = sign(v)``: ``dx/dt = A x + B (u - fc s)``, propagated
  with the matrix exponentials of :func:`jitterloop.plant.discretize.zoh_step`;
- sticking: ``dx/dt = (I - B c_v / c_v B) A x`` (the friction that keeps
  ``dv/dt = 0``), propagated with its own matrix exponential.

The mode ends where its guard crosses zero (``s v`` for slipping,
``fc - |f|`` for sticking). The guard is evaluated in closed form at ``K``
sub-points of the interval and the first sign change is refined by Brent's
method to ``1e-12`` of the interval; the state at the switch is computed
from the segment start in closed form, so no error accumulates. For a
first-order plant the slipping velocity is monotonic between events, so the
sub-grid cannot miss a crossing; for oscillatory plants a velocity reversal
and return within ``dt / K`` would be missed (``K = 8`` by default).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import ClassVar

import numpy as np
from scipy.linalg import expm
from scipy.optimize import brentq

from jitterloop.plant.discretize import zoh_step
from jitterloop.plant.lti import LtiPlant
from jitterloop.plant.effects.base import Effect, EffectError, check_range

__all__ = ["CoulombFriction", "STUCK"]

#: Mode value while the velocity is held at zero.
STUCK = 0


@lru_cache(maxsize=4096)
def _slip_step(plant: LtiPlant, tau: float):
    return zoh_step(plant, tau)


@lru_cache(maxsize=256)
def _stuck_matrix(plant: LtiPlant, cv_key: tuple) -> np.ndarray:
    cv = np.asarray(cv_key)
    B = plant.B[:, 0]
    P = np.eye(plant.order) - np.outer(B, cv) / (cv @ B)
    return P @ plant.A


@lru_cache(maxsize=256)
def _stuck_modal(plant: LtiPlant, cv_key: tuple):
    As = _stuck_matrix(plant, cv_key)
    n = As.shape[0]
    scale = max(np.linalg.norm(As), 1e-300)
    powers = [np.eye(n)]
    for _ in range(n):
        powers.append(powers[-1] @ As)
    if np.linalg.norm(powers[-1]) <= 1e-12 * scale**n:
        return ("nilpotent", powers[:-1])  # e^{A t} = sum_k A^k t^k / k!, exactly
    lam, V = np.linalg.eig(As)
    if np.linalg.cond(V) > 1e6:
        return None
    return ("modal", (lam, V, np.linalg.inv(V)))


@lru_cache(maxsize=4096)
def _stuck_step(plant: LtiPlant, cv_key: tuple, tau: float) -> np.ndarray:
    """``e^{A_s tau}`` of the sticking flow (modal closed form, else ``expm``)."""
    modal = _stuck_modal(plant, cv_key)
    if modal is None:
        return expm(_stuck_matrix(plant, cv_key) * tau)
    kind, data = modal
    if kind == "nilpotent":
        out = np.zeros_like(data[0])
        fact = 1.0
        for k, Pk in enumerate(data):
            fact *= max(k, 1)
            out = out + Pk * (tau**k / fact)
        return out
    lam, V, Vinv = data
    M = (V * np.exp(lam * tau)) @ Vinv
    return M.real if np.iscomplexobj(M) else M


@lru_cache(maxsize=256)
def _grid(plant: LtiPlant, dt: float, K: int):
    taus = dt * np.arange(1, K + 1) / K
    Es, Gs = zip(*(zoh_step(plant, float(t)) for t in taus))
    return taus, np.stack(Es), np.stack([g[:, 0] for g in Gs])


@dataclass(frozen=True)
class CoulombFriction(Effect):
    """Coulomb friction of level ``fc`` (input units) against the velocity.

    Parameters
    ----------
    fc : float
        Friction level, ``fc >= 0``.
    velocity : {"auto", "output", "derivative"}
        What the velocity is: ``y`` (first-order velocity plants; the
        ``auto`` choice for order 1) or ``dy/dt`` (``auto`` for order >= 2).
    substeps : int
        Guard evaluations per interval before root refinement.

    Examples
    --------
    >>> from jitterloop.plant.lti import plant_from_tf
    >>> p = plant_from_tf([1.0], [1.0, 1.0])
    >>> x, mode = CoulombFriction(0.5).flow(p, np.zeros(1), STUCK, 0.4, 1.0)
    >>> float(x[0]), mode          # 0.4 < fc: it stays stuck
    (0.0, 0)
    """

    fc: float
    velocity: str = "auto"
    substeps: int = 8
    name: ClassVar[str] = "coulomb_friction"
    stage: ClassVar[str] = "force"
    main: ClassVar[str] = "fc"
    param_names: ClassVar[tuple[str, ...]] = ("fc",)

    def __post_init__(self) -> None:
        object.__setattr__(self, "fc", check_range(self.name, "fc", self.fc, lo=0.0))
        if self.velocity not in ("auto", "output", "derivative"):
            raise EffectError(
                f"coulomb_friction: expected velocity 'auto', 'output' or 'derivative', got {self.velocity!r}"
            )
        if int(self.substeps) < 1:
            raise EffectError(f"coulomb_friction: expected substeps >= 1, got {self.substeps!r}")

    def velocity_row(self, plant: LtiPlant) -> np.ndarray:
        """``c_v`` with ``v = c_v x``; checks that the input drives ``dv/dt``."""
        kind = self.velocity
        if kind == "auto":
            kind = "output" if plant.order == 1 else "derivative"
        C = plant.C[0]
        if kind == "output":
            cv = C.copy()
        else:
            if abs(C @ plant.B[:, 0]) > 1e-12:
                raise EffectError(
                    "coulomb_friction: velocity = dy/dt needs a plant of relative degree >= 2 (C B = 0)"
                )
            cv = C @ plant.A
        if not cv @ plant.B[:, 0] > 0:
            raise EffectError("coulomb_friction: expected the input to accelerate the velocity (c_v B > 0)")
        return cv

    def velocity_of(self, plant: LtiPlant, x) -> float:
        """The velocity ``c_v x``."""
        return float(self.velocity_row(plant) @ np.asarray(x, float))

    # -- the hybrid flow ---------------------------------------------------------------

    @property
    def levels(self) -> tuple[float, float]:
        """``(fc_pos, fc_neg)``: the friction magnitude against positive and negative velocity."""
        return (self.fc, self.fc)

    def _decide(self, plant, cv, cvB, x, u) -> int:
        """Mode at zero velocity: stick if friction can hold the body, else slip."""
        fp, fn = self.levels
        drive = cv @ plant.A @ x + cvB * u
        if drive - cvB * fp > 0:
            return 1
        if drive + cvB * fn < 0:
            return -1
        return STUCK

    def flow(self, plant: LtiPlant, x, mode: int, u: float, dt: float) -> tuple[np.ndarray, int]:
        """Propagate ``(x, mode)`` over ``dt`` under the constant input ``u``.

        ``mode`` is ``+1`` / ``-1`` (slipping with that velocity sign) or
        :data:`STUCK`; pass the previous mode (any value is re-checked when the
        velocity is zero).
        """
        x = np.asarray(x, float).copy()
        cv = self.velocity_row(plant)
        cvB = float(cv @ plant.B[:, 0])
        cv_key = tuple(cv.tolist())
        A = plant.A
        K = int(self.substeps)
        t = 0.0
        v = float(cv @ x)
        if v > 0:
            mode = 1
        elif v < 0:
            mode = -1
        else:
            mode = self._decide(plant, cv, cvB, x, u)
        for _ in range(10_000):  # mode switches within one interval
            T = dt - t
            if T <= 0:
                break
            full = t == 0.0
            if mode != STUCK:
                s = float(mode)
                ue = u - self.levels[0] if s > 0 else u + self.levels[1]
                if full:
                    taus, Es, Gs = _grid(plant, float(dt), K)
                else:
                    taus = T * np.arange(1, K + 1) / K
                    EG = [_slip_step(plant, float(tt)) for tt in taus]
                    Es = np.stack([e for e, _ in EG])
                    Gs = np.stack([g[:, 0] for _, g in EG])
                xs = Es @ x + Gs * ue
                g = s * (xs @ cv)
                hit = np.flatnonzero(g <= 0.0)
                if hit.size == 0:
                    x = xs[-1]
                    break
                j = int(hit[0])

                def guard(tt, x=x, ue=ue, s=s):
                    E, G = _slip_step(plant, float(tt))
                    return s * float(cv @ (E @ x + G[:, 0] * ue))

                lo = 0.0 if j == 0 else float(taus[j - 1])
                if j == 0:
                    # find a point with the guard still positive (it is 0 at tau = 0 when starting from rest)
                    lo_val = guard(lo)
                    if lo_val <= 0.0:
                        tt = float(taus[0])
                        lo = None
                        for _m in range(60):
                            tt *= 0.5
                            if guard(tt) > 0:
                                lo = tt
                                break
                        if lo is None:  # cannot leave zero velocity: treat as stuck
                            mode = STUCK
                            continue
                hi = float(taus[j])
                tau_star = brentq(guard, lo, hi, xtol=1e-12 * max(dt, 1e-300), rtol=4 * np.finfo(float).eps)
                E, G = _slip_step(plant, float(tau_star))
                x = E @ x + G[:, 0] * ue
                x = x - (cv @ x) * cv / (cv @ cv)  # exactly zero velocity at the switch
                t += tau_star
                mode = self._decide(plant, cv, cvB, x, u)
                if mode == -s:
                    pass  # slips on in the other direction
            else:
                taus = T * np.arange(1, K + 1) / K
                Ms = np.stack([_stuck_step(plant, cv_key, float(tt)) for tt in taus])
                xs = Ms @ x

                def force(xx):
                    return u + float(cv @ A @ xx) / cvB

                fp, fn = self.levels

                def margin(f, fp=fp, fn=fn):
                    return min(fp - f, f + fn)

                g = np.array([margin(force(xx)) for xx in xs])
                hit = np.flatnonzero(g < 0.0)
                if hit.size == 0:
                    x = xs[-1]
                    break
                j = int(hit[0])
                lo = 0.0 if j == 0 else float(taus[j - 1])

                def guard_s(tt, x=x):
                    return margin(force(_stuck_step(plant, cv_key, float(tt)) @ x))

                if guard_s(lo) < 0:
                    mode = int(np.sign(force(x)))
                    continue
                tau_star = brentq(guard_s, lo, float(taus[j]), xtol=1e-12 * max(dt, 1e-300))
                x = _stuck_step(plant, cv_key, float(tau_star)) @ x
                t += tau_star
                f = force(x)
                mode = 1 if f > 0.5 * (fp - fn) else -1
        return x, mode
