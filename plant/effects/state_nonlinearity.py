"""State nonlinearity: cubic stiffness and cubic damping at the plant input (Duffing).

What it models: a force ``-k3 y^3 - c3 v^3`` added to the plant input,
``y`` the output and ``v`` its velocity (``dy/dt`` for a plant of relative
degree two or more, ``y`` itself for a first-order plant). On the unit-mass
oscillator ``1 / (s^2 + c s + k)`` this is Duffing's equation
``x'' + c x' + k x + k3 x^3 = u`` (a hardening spring for ``k3 > 0``,
softening for ``k3 < 0``), with cubic damping ``c3 x'^3`` added. What it
omits: other polynomial orders (a quadratic, asymmetric spring), hysteresis
and memory in the nonlinearity, and everything that is not a function of the
output and its velocity.

Method (not closed form: the flow is nonlinear): between input events the
input is constant and the state is integrated by the classical fourth-order
Runge-Kutta method on equal sub-steps, as many as keep the step times the
norm of the local Jacobian ``A - B (3 k3 y^2 C + 3 c3 v^2 c_v)`` (a bound on it) at
or below 0.1 (at least ``substeps``): a local error of about ``1e-7`` of the state per
step. A test checks it against ``scipy.integrate.solve_ivp`` (DOP853, tight
tolerances) on a fine grid.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from functools import lru_cache
from typing import ClassVar

import numpy as np

from jitterloop.plant.lti import LtiPlant
from jitterloop.plant.effects.base import Effect, EffectError, check_finite

__all__ = ["StateNonlinearity", "CubicKernel"]

#: Largest step times local-Jacobian norm of the Runge-Kutta sub-steps.
RK_STEP = 0.1


@lru_cache(maxsize=256)
def _norm(plant: LtiPlant) -> float:
    return float(np.linalg.norm(plant.A, 2))


@lru_cache(maxsize=256)
def _balanced(plant: LtiPlant) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """``(t, A_b, B_b, C_b, ||A_b||)`` of the diagonally balanced realisation ``x = diag(t) z``.

    Orders 1 and 2 stay as they are (their plain-float kernel matches the
    flow step for step). Why: the companion form of a plant with large coefficients has a norm
    far above its eigenvalues (3150 against 21 for a third-order drive),
    and the Runge-Kutta step bound follows the norm. The scaling is by
    powers of two (:func:`scipy.linalg.matrix_balance`), so moving between
    the two coordinates is exact in floating point.
    """
    from scipy.linalg import matrix_balance

    if plant.order <= 2:  # the plain-float kernel's route (CubicKernel): same steps as before, no scaling
        return np.ones(plant.order), plant.A, plant.B[:, 0], plant.C[0], _norm(plant)
    A_b, T = matrix_balance(plant.A, permute=False)
    t = np.diag(T).copy()
    return t, A_b, plant.B[:, 0] / t, plant.C[0] * t, float(np.linalg.norm(A_b, 2))


class CubicKernel:
    """The Runge-Kutta flow of one interval length ``dt``, in plain floats for orders 1 and 2.

    :meth:`step` does what :meth:`StateNonlinearity.flow` does (the same
    sub-step count, the same stages) without small-array overhead; higher
    orders call ``flow``.
    """

    __slots__ = ("effect", "plant", "dt", "n", "coef", "jn0", "jy", "jv", "big")

    def __init__(self, effect, plant: LtiPlant, dt: float):
        self.effect, self.plant, self.dt = effect, plant, float(dt)
        self.n = plant.order
        cv = effect.velocity_row(plant)
        B = plant.B[:, 0]
        nb = float(np.linalg.norm(B))
        self.jn0 = _norm(plant)
        self.jy = 3.0 * nb * abs(effect.k3)
        self.jv = 3.0 * nb * abs(effect.c3) * float(np.linalg.norm(cv))
        self.coef = tuple(float(v) for v in np.concatenate([plant.A.ravel(), B, plant.C[0], cv]))
        self.big = None
        if self.n > 2:
            # flow's balanced coordinates, as plain floats: (t, rows of A_b, B_b, C_b, c_v t, ||A_b||, ||B_b||,
            # ||C_b||, ||c_v t||)
            t, A_b, B_b, C_b, norm_a = _balanced(plant)
            cv_b = cv * t
            self.big = (tuple(float(v) for v in t), tuple(tuple(float(v) for v in row) for row in A_b),
                        tuple(float(v) for v in B_b), tuple(float(v) for v in C_b), tuple(float(v) for v in cv_b),
                        float(norm_a), float(np.linalg.norm(B_b)), float(np.linalg.norm(C_b)),
                        float(np.linalg.norm(cv_b)))

    def step(self, x: np.ndarray, mode: int, u: float) -> tuple[np.ndarray, int]:
        """``flow(plant, x, mode, u, dt)``."""
        if self.n > 2:
            return self._step_balanced(x, mode, u)
        k3, c3 = self.effect.k3, self.effect.c3
        dt = self.dt
        if self.n == 1:
            a, b, c, d = self.coef
            x0 = float(x[0])
            y, v = c * x0, d * x0
            _check(y, v)
            steps = _steps(dt, self.jn0 + self.jy * y * y + self.jv * v * v, self.effect.substeps)
            s = dt / steps
            hs, s6 = 0.5 * s, s / 6.0

            def f(x0):
                y, v = c * x0, d * x0
                return a * x0 + b * (u - k3 * y * y * y - c3 * v * v * v)

            for _ in range(steps):
                k1 = f(x0)
                k2 = f(x0 + hs * k1)
                k3_ = f(x0 + hs * k2)
                k4 = f(x0 + s * k3_)
                x0 = x0 + s6 * (k1 + 2 * k2 + 2 * k3_ + k4)
                if not math.isfinite(x0):
                    raise EffectError(_DIVERGED)
            return np.array([x0]), mode
        a00, a01, a10, a11, b0, b1, c0, c1, d0, d1 = self.coef
        x0, x1 = float(x[0]), float(x[1])
        y, v = c0 * x0 + c1 * x1, d0 * x0 + d1 * x1
        _check(y, v)
        steps = _steps(dt, self.jn0 + self.jy * y * y + self.jv * v * v, self.effect.substeps)
        s = dt / steps
        hs, s6 = 0.5 * s, s / 6.0
        for _ in range(steps):
            y, v = c0 * x0 + c1 * x1, d0 * x0 + d1 * x1
            w = u - k3 * y * y * y - c3 * v * v * v
            p0, p1 = a00 * x0 + a01 * x1 + b0 * w, a10 * x0 + a11 * x1 + b1 * w
            z0, z1 = x0 + hs * p0, x1 + hs * p1
            y, v = c0 * z0 + c1 * z1, d0 * z0 + d1 * z1
            w = u - k3 * y * y * y - c3 * v * v * v
            q0, q1 = a00 * z0 + a01 * z1 + b0 * w, a10 * z0 + a11 * z1 + b1 * w
            z0, z1 = x0 + hs * q0, x1 + hs * q1
            y, v = c0 * z0 + c1 * z1, d0 * z0 + d1 * z1
            w = u - k3 * y * y * y - c3 * v * v * v
            r0, r1 = a00 * z0 + a01 * z1 + b0 * w, a10 * z0 + a11 * z1 + b1 * w
            z0, z1 = x0 + s * r0, x1 + s * r1
            y, v = c0 * z0 + c1 * z1, d0 * z0 + d1 * z1
            w = u - k3 * y * y * y - c3 * v * v * v
            t0, t1 = a00 * z0 + a01 * z1 + b0 * w, a10 * z0 + a11 * z1 + b1 * w
            x0 = x0 + s6 * (p0 + 2 * q0 + 2 * r0 + t0)
            x1 = x1 + s6 * (p1 + 2 * q1 + 2 * r1 + t1)
            if not (math.isfinite(x0) and math.isfinite(x1)):
                raise EffectError(_DIVERGED)
        return np.array([x0, x1]), mode

    def _step_balanced(self, x, mode: int, u: float) -> tuple[np.ndarray, int]:
        """:meth:`StateNonlinearity.flow` for orders above two, in plain floats (the same sub-step count and
        stages, in the same balanced coordinates; only the order of the sums in a product differs)."""
        t, A, B, C, cv, norm_a, nb, nc, ncv = self.big
        k3, c3 = self.effect.k3, self.effect.c3
        dt = self.dt
        z = [float(xi) / ti for xi, ti in zip(x, t)]
        y = sum(c * zi for c, zi in zip(C, z))
        v = sum(c * zi for c, zi in zip(cv, z))
        _check(y, v)
        jn = norm_a + 3.0 * nb * (abs(k3) * y * y * nc + abs(c3) * v * v * ncv)
        steps = int(min(max(math.ceil(dt * jn / RK_STEP), int(self.effect.substeps)), 100_000))
        s = dt / steps
        hs, s6 = 0.5 * s, s / 6.0

        def rhs(z):
            yy = sum(c * zi for c, zi in zip(C, z))
            vv = sum(c * zi for c, zi in zip(cv, z))
            w = u - k3 * yy * yy * yy - c3 * vv * vv * vv
            return [sum(a * zi for a, zi in zip(row, z)) + b * w for row, b in zip(A, B)]

        for _ in range(steps):
            k1 = rhs(z)
            k2 = rhs([zi + hs * ki for zi, ki in zip(z, k1)])
            k3_ = rhs([zi + hs * ki for zi, ki in zip(z, k2)])
            k4 = rhs([zi + s * ki for zi, ki in zip(z, k3_)])
            z = [zi + s6 * (a + 2 * b + 2 * c + d) for zi, a, b, c, d in zip(z, k1, k2, k3_, k4)]
            if not all(math.isfinite(zi) for zi in z):
                raise EffectError(_DIVERGED)
        return np.array([zi * ti for zi, ti in zip(z, t)]), mode


_DIVERGED = "state_nonlinearity: the state diverged (softening spring past its turning point?)"


def _check(y: float, v: float) -> None:
    if not (abs(y) < 1e100 and abs(v) < 1e100):
        raise EffectError(_DIVERGED)


def _steps(dt: float, jn: float, substeps: int) -> int:
    """Runge-Kutta sub-steps keeping ``step * jn <= RK_STEP`` (at least ``substeps``, at most 100 000)."""
    return int(min(max(math.ceil(dt * jn / RK_STEP), int(substeps)), 100_000))


@dataclass(frozen=True)
class StateNonlinearity(Effect):
    """Cubic stiffness ``k3`` and cubic damping ``c3`` at the plant input.

    Parameters
    ----------
    k3 : float
        Cubic stiffness (input units per output cubed).
    c3 : float
        Cubic damping (input units per velocity cubed); needs a velocity
        (first-order plant, or relative degree >= 2).
    substeps : int
        Fewest Runge-Kutta sub-steps per interval.

    Examples
    --------
    >>> from jitterloop.plant.lti import plant_from_tf
    >>> p = plant_from_tf([1.0], [1.0, 0.0, 1.0])
    >>> x, _ = StateNonlinearity(0.0).flow(p, np.array([1.0, 0.0]), 0, 0.0, np.pi)
    >>> round(float(x[0]), 6)      # the linear oscillator half a period later
    -1.0
    """

    k3: float
    c3: float = 0.0
    substeps: int = 2
    name: ClassVar[str] = "state_nonlinearity"
    stage: ClassVar[str] = "force"
    main: ClassVar[str] = "k3"
    param_names: ClassVar[tuple[str, ...]] = ("k3", "c3")

    def __post_init__(self) -> None:
        object.__setattr__(self, "k3", check_finite(self.name, "k3", self.k3))
        object.__setattr__(self, "c3", check_finite(self.name, "c3", self.c3))
        if int(self.substeps) < 1:
            raise EffectError(f"state_nonlinearity: expected substeps >= 1, got {self.substeps!r}")

    def velocity_row(self, plant: LtiPlant) -> np.ndarray:
        """``c_v`` with ``v = c_v x`` (``y`` for order 1, ``dy/dt`` for relative degree >= 2)."""
        C = plant.C[0]
        if plant.order == 1:
            return C.copy()
        if abs(C @ plant.B[:, 0]) > 1e-12:
            if self.c3 != 0.0:
                raise EffectError("state_nonlinearity: cubic damping needs dy/dt, i.e. relative degree >= 2 (C B = 0)")
            return np.zeros_like(C)
        return C @ plant.A

    def _rhs(self, plant, cv, x, u):
        y = np.float64(plant.C[0] @ x)
        v = np.float64(cv @ x)
        with np.errstate(over="ignore", invalid="ignore"):
            return plant.A @ x + plant.B[:, 0] * (u - self.k3 * y**3 - self.c3 * v**3)

    def kernel(self, plant: LtiPlant, dt: float) -> CubicKernel:
        """The flow over intervals of length ``dt`` (:class:`CubicKernel`)."""
        return CubicKernel(self, plant, dt)

    def flow(self, plant: LtiPlant, x, mode: int, u: float, dt: float) -> tuple[np.ndarray, int]:
        """Propagate ``x`` over ``dt`` under the constant input ``u`` (``mode`` is passed through)."""
        x = np.asarray(x, float).copy()
        if dt <= 0:
            return x, mode
        # integrate in the balanced coordinates z = x / t (the same flow; a step bound from a smaller norm)
        t, A, B, C, norm_a = _balanced(plant)
        cv = self.velocity_row(plant) * t
        z = x / t
        y, v = float(C @ z), float(cv @ z)
        if not (abs(y) < 1e100 and abs(v) < 1e100):
            raise EffectError(_DIVERGED)
        # a bound on the norm of the local Jacobian A - B (3 k3 y^2 C + 3 c3 v^2 c_v)
        nb = float(np.linalg.norm(B))
        jn = norm_a + 3.0 * nb * (abs(self.k3) * y * y * float(np.linalg.norm(C))
                                  + abs(self.c3) * v * v * float(np.linalg.norm(cv)))
        steps = int(min(max(np.ceil(dt * jn / RK_STEP), int(self.substeps)), 100_000))
        s = dt / steps
        k3c, c3c = self.k3, self.c3

        def rhs(z):
            with np.errstate(over="ignore", invalid="ignore"):  # a diverging state is caught after the step
                yy = np.float64(C @ z)
                vv = np.float64(cv @ z)
                return A @ z + B * (u - k3c * yy**3 - c3c * vv**3)

        for _ in range(steps):
            k1 = rhs(z)
            k2 = rhs(z + 0.5 * s * k1)
            k3 = rhs(z + 0.5 * s * k2)
            k4 = rhs(z + s * k3)
            z = z + (s / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            if not np.all(np.isfinite(z)):
                raise EffectError(_DIVERGED)
        x = z * t
        return x, mode
