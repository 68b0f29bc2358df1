"""Sampling-to-actuation delay sequences: ref, rd75, rd100, gam, file.

Each profile is a distribution of ``tau_k``, the time from the sample at
``kh`` to the moment the actuator applies ``u(k)``, drawn i.i.d. per sample
from a seeded generator. All draws go through the profile's quantile function
``ppf`` from one stream of uniforms, so two profiles with the same seed use
common random numbers, and expectations (the model-2 theory) come from
Gauss-Legendre quadrature of ``ppf`` with no sampling error.

Profiles (section 4 of the paper; ``ref`` is the constant MAC + computing
delay, 8.2 ms first order, 0.76 ms second order):

``ref``
    ``tau = ref``.
``rd75``
    ``tau = ref + U(0, 0.75 h)``.
``rd100``
    ``tau = ref + U(0, h - ref)``: uniform over ``[ref, h)``, the paper's
    "ref + U(0, h)" kept below ``h`` (identical to drawing ``ref + U(0, h)``
    and redrawing values at or above ``h``).
``gam``
    ``tau = h (1 - X)``, ``X ~ Gamma(shape 2, scale 0.12)`` truncated to
    ``tau`` in ``[ref, h)``. The paper only says "a gamma distribution
    modified to concentrate the values in the upper half of the sampling
    period"; this mirror image puts 92 % of the mass above ``h/2``, the mode
    at ``0.88 h`` and the mean at ``0.76 h`` (see ``jitterloop report``'s
    figures 3 and 4).
``uniform``
    ``tau = ref + U(0, bound h)`` kept below ``h`` (``bound`` in ``[0, 1]``):
    the family of the delay-bound sweeps; ``rd75`` is ``bound = 0.75``.
``file``
    A CSV column of delays in seconds, one per sample.

Each profile is a small class in :data:`DELAY_PROFILES` (name -> class),
with its own parameters, ``ppf``, ``bounds`` and ``expect``; a new profile is
one class with :func:`register_delay_profile`, and the command-line help
(:func:`profiles_help`) and every validation read the registry.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field, fields
from functools import lru_cache
from pathlib import Path
from typing import ClassVar

import numpy as np

from jitterloop.plant.paper import GAM_SCALE, GAM_SHAPE, RD75_BOUND

__all__ = [
    "DelayProfile", "DelayProfileError", "DELAY_PROFILES", "PAPER_DELAYS", "register_delay_profile",
    "delay_profile", "profile_from_spec", "profiles_help", "read_delay_file",
    "Ref", "Rd75", "Rd100", "Gam", "Uniform", "FileDelays",
]

#: The paper's four delay sequences (section 4), in its order.
PAPER_DELAYS: tuple[str, ...] = ("ref", "rd75", "rd100", "gam")


@lru_cache(maxsize=1)
def _gauss_legendre() -> tuple[np.ndarray, np.ndarray]:
    """256-point Gauss-Legendre rule on [-1, 1] (computed once, on first use)."""
    return np.polynomial.legendre.leggauss(256)


class DelayProfileError(ValueError):
    """A delay profile that cannot be built as asked."""


#: Registered profiles by name, in registration order.
DELAY_PROFILES: dict[str, type["DelayProfile"]] = {}


def register_delay_profile(cls):
    """Class decorator: add a :class:`DelayProfile` subclass to :data:`DELAY_PROFILES` under ``cls.name``."""
    if not (isinstance(cls, type) and issubclass(cls, DelayProfile) and cls.name):
        raise TypeError("register_delay_profile: expected a DelayProfile subclass with a name")
    if cls.name in DELAY_PROFILES:
        raise ValueError(f"delay profile {cls.name!r} is registered already")
    DELAY_PROFILES[cls.name] = cls
    return cls


@dataclass(frozen=True)
class DelayProfile:
    """An i.i.d. delay distribution for one sampling period (base class).

    Subclasses set ``name`` and ``help``, add their own parameters as
    fields and implement :meth:`ppf`; :meth:`sequence`, :meth:`expect` and
    :attr:`bounds` follow from it.

    Parameters
    ----------
    h : float
        Sampling period (s).
    ref : float
        Constant MAC + computing delay (s), ``0 <= ref < h``.

    Examples
    --------
    >>> p = delay_profile("rd75", h=2.8, ref=8.2e-3)
    >>> tau = p.sequence(1000, seed=1)
    >>> bool(tau.min() >= 8.2e-3 and tau.max() <= 8.2e-3 + 0.75 * 2.8)
    True
    >>> round(p.expect(lambda t: t), 4)   # ref + 0.375 h
    1.0582
    """

    name: ClassVar[str] = ""
    help: ClassVar[str] = ""

    h: float
    ref: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.h) and self.h > 0):
            raise DelayProfileError(f"delay profile {self.name!r}: expected h > 0, got {self.h!r}")
        if not (0 <= self.ref < self.h):
            raise DelayProfileError(
                f"delay profile {self.name!r}: expected 0 <= ref < h = {self.h}, got ref = {self.ref!r}"
            )

    def params(self) -> dict:
        """The profile's own parameters (beyond ``h`` and ``ref``), as plain values."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("h", "ref") and f.repr}

    def spec(self) -> dict:
        """``{"name", "h", "ref", **params}``: enough to build the profile again (:func:`profile_from_spec`)."""
        return {"name": self.name, "h": float(self.h), "ref": float(self.ref), **self.params()}

    @property
    def bounds(self) -> tuple[float, float]:
        """``(min, max)`` of the support."""
        lo, hi = self.ppf(np.array([0.0, 1.0]))
        return float(lo), float(hi)

    def ppf(self, p) -> np.ndarray:  # pragma: no cover - every registered profile overrides it
        """Quantile function: the delay at cumulative probability ``p``."""
        raise NotImplementedError

    def sequence(self, n: int, seed: int | None) -> np.ndarray:
        """``n`` delays ``tau_0..tau_{n-1}`` for a seed, all through :meth:`ppf` (common random numbers)."""
        u = np.random.default_rng(seed).random(n)
        return self.ppf(u)

    def expect(self, f):
        """``E[f(tau)]`` by Gauss-Legendre quadrature over the quantile function."""
        nodes, weights = _gauss_legendre()
        taus = self.ppf(0.5 * (nodes + 1.0))
        return sum(0.5 * w * f(float(t)) for w, t in zip(weights, taus))


@register_delay_profile
@dataclass(frozen=True)
class Ref(DelayProfile):
    """``tau = ref``: the constant MAC + computing delay."""

    name: ClassVar[str] = "ref"
    help: ClassVar[str] = "the constant MAC + computing delay ref"

    def ppf(self, p) -> np.ndarray:
        """Quantile function: ``ref`` everywhere."""
        return np.full_like(np.asarray(p, float), self.ref)

    def expect(self, f):
        """``f(ref)``."""
        return f(self.ref)


@register_delay_profile
@dataclass(frozen=True)
class Rd75(DelayProfile):
    """``tau = ref + U(0, 0.75 h)``."""

    name: ClassVar[str] = "rd75"
    help: ClassVar[str] = "ref + U(0, 0.75 h)"

    def ppf(self, p) -> np.ndarray:
        """Quantile function of ``ref + U(0, 0.75 h)``."""
        return self.ref + RD75_BOUND * self.h * np.asarray(p, float)


@register_delay_profile
@dataclass(frozen=True)
class Rd100(DelayProfile):
    """``tau = ref + U(0, h - ref)``: uniform over ``[ref, h)``."""

    name: ClassVar[str] = "rd100"
    help: ClassVar[str] = "ref + U(0, h - ref), uniform over [ref, h)"

    def ppf(self, p) -> np.ndarray:
        """Quantile function of ``U(ref, h)``."""
        return self.ref + (self.h - self.ref) * np.asarray(p, float)


@register_delay_profile
@dataclass(frozen=True)
class Gam(DelayProfile):
    """``tau = h (1 - X)``, ``X ~ Gamma(shape, scale)`` truncated to ``tau`` in ``[ref, h)``.

    Parameters
    ----------
    shape, scale : float
        Of the gamma distribution (defaults: :data:`jitterloop.plant.paper.GAM_SHAPE`,
        :data:`~jitterloop.plant.paper.GAM_SCALE`).
    """

    name: ClassVar[str] = "gam"
    help: ClassVar[str] = "h (1 - X), X ~ Gamma(shape, scale) truncated to [ref, h) (default shape 2, scale 0.12)"

    shape: float = GAM_SHAPE
    scale: float = GAM_SCALE

    def __post_init__(self) -> None:
        super().__post_init__()
        for what in ("shape", "scale"):
            v = getattr(self, what)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise DelayProfileError(f"delay profile 'gam': expected {what} > 0, got {v!r}")

    def ppf(self, p) -> np.ndarray:
        """Quantile function, through the regularised incomplete gamma function."""
        from scipy.special import gammainc, gammaincinv  # deferred: the command line's --help stays fast

        p = np.asarray(p, float)
        # tau = h (1 - X) in [ref, h)  <=>  X in (0, 1 - ref/h]
        # Gamma(k, scale s): cdf(x) = P(k, x / s), ppf(q) = s P^-1(k, q) (regularised
        # incomplete gamma; scipy.special, which imports far faster than scipy.stats)
        f_hi = gammainc(self.shape, (1.0 - self.ref / self.h) / self.scale)
        # p = 0 maps to the largest X (smallest tau) so that ppf increases with p.
        x = self.scale * gammaincinv(self.shape, f_hi * (1.0 - p))
        return self.h * (1.0 - x)


@register_delay_profile
@dataclass(frozen=True)
class Uniform(DelayProfile):
    """``tau = ref + U(0, bound h)`` kept below ``h``: the family of the delay-bound sweeps.

    Parameters
    ----------
    bound : float
        The variable part's span as a fraction of ``h``, in ``[0, 1]``.
    """

    name: ClassVar[str] = "uniform"
    help: ClassVar[str] = "ref + U(0, bound h) kept below h (bound in [0, 1], default 1)"

    bound: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        b = self.bound
        if isinstance(b, bool) or not (isinstance(b, (int, float)) and 0.0 <= b <= 1.0):
            raise DelayProfileError(f"delay profile 'uniform': expected 0 <= bound <= 1, got {b!r}")

    def ppf(self, p) -> np.ndarray:
        """Quantile function of ``ref + U(0, min(bound h, h - ref))``."""
        return self.ref + min(self.bound * self.h, self.h - self.ref) * np.asarray(p, float)


@register_delay_profile
@dataclass(frozen=True)
class FileDelays(DelayProfile):
    """A recorded sequence of delays in seconds, one per sample (a seed is ignored).

    Parameters
    ----------
    values : tuple of float
        The delays.
    path : str, optional
        Where they were read from (recorded with the run).
    """

    name: ClassVar[str] = "file"
    help: ClassVar[str] = "a CSV column 'tau' of delays in seconds, one per sample (--delay-file)"

    values: tuple[float, ...] = field(default=(), repr=False)
    path: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        v = np.asarray(self.values, float)
        if v.size == 0 or not np.all(np.isfinite(v)) or np.any(v < 0):
            raise DelayProfileError("delay profile 'file': expected finite delays >= 0 seconds")

    def params(self) -> dict:
        """The file's path and its delays (a recording then holds the exact sequence)."""
        return {"path": self.path, "values": [float(t) for t in self.values]}

    @property
    def bounds(self) -> tuple[float, float]:
        """``(min, max)`` of the recorded delays."""
        return float(min(self.values)), float(max(self.values))

    def ppf(self, p) -> np.ndarray:
        """Empirical quantile of the recorded delays."""
        return np.quantile(np.asarray(self.values), np.asarray(p, float))

    def sequence(self, n: int, seed: int | None) -> np.ndarray:
        """The first ``n`` recorded delays."""
        if len(self.values) < n:
            raise DelayProfileError(f"delay file holds {len(self.values)} delays, the run needs {n}")
        return np.asarray(self.values[:n], float)

    def expect(self, f):
        """The mean of ``f`` over the recorded delays."""
        return sum(f(t) for t in self.values) / len(self.values)


def read_delay_file(path, column: str = "tau") -> tuple[float, ...]:
    """Read a CSV with a header row and a column of delays in seconds."""
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            rows = [(reader.line_num, row) for row in reader]
            fields_ = reader.fieldnames or []
    except OSError as exc:
        raise DelayProfileError(f"delay file {path}: cannot read it ({exc.strerror})") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise DelayProfileError(f"delay file {path}: not a CSV text file ({exc})") from None
    if column not in fields_:
        raise DelayProfileError(f"delay file {path}: expected a header row with a {column!r} column")
    if not rows:
        raise DelayProfileError(f"delay file {path}: the header is there but no delay follows it")
    out = []
    for i, row in rows:
        try:
            out.append(float(row[column]))
        except (TypeError, ValueError):
            raise DelayProfileError(
                f"delay file {path}, line {i}: expected a number in column {column!r}, got {row[column]!r}"
            ) from None
    return tuple(out)


def _profile_class(name: str) -> type[DelayProfile]:
    try:
        return DELAY_PROFILES[name]
    except (KeyError, TypeError):
        raise DelayProfileError(f"unknown delay profile {name!r}; valid profiles: {', '.join(DELAY_PROFILES)}") from None


def delay_profile(name: str, h: float, ref: float, path=None, bound: float = 1.0, **params) -> DelayProfile:
    """Build a registered profile by name.

    Parameters
    ----------
    name : str
        A key of :data:`DELAY_PROFILES`.
    h, ref : float
        Sampling period and constant delay (s).
    path : path-like, optional
        The CSV that ``file`` reads.
    bound : float
        ``uniform``'s bound (ignored by the others).
    **params
        Further parameters of the profile (``gam``'s ``shape``/``scale``).
    """
    cls = _profile_class(name)
    if cls is FileDelays:
        if path is None:
            raise DelayProfileError("delay profile 'file' needs a path to a CSV of delays")
        return FileDelays(h, ref, read_delay_file(path), str(path))
    if cls is Uniform:
        params = {"bound": bound, **params}
    own = {f.name for f in fields(cls)} - {"h", "ref"}
    unknown = sorted(set(params) - own)
    if unknown:
        raise DelayProfileError(f"delay profile {name!r}: unknown parameter(s) {', '.join(unknown)}; "
                                f"it takes {', '.join(sorted(own)) or 'none'}")
    return cls(h, ref, **params)


def profile_from_spec(spec: dict) -> DelayProfile:
    """The profile of :meth:`DelayProfile.spec` (as a recording stores it)."""
    if not isinstance(spec, dict) or "name" not in spec:
        raise DelayProfileError(f"delay profile spec: expected an object with a 'name', got {spec!r}")
    cls = _profile_class(spec["name"])
    kw = {k: v for k, v in spec.items() if k != "name"}
    if cls is FileDelays:
        kw["values"] = tuple(float(t) for t in kw.get("values", ()))
    try:
        return cls(**kw)
    except TypeError as exc:
        raise DelayProfileError(f"delay profile spec {spec.get('name')!r}: {exc}") from None


def profiles_help() -> str:
    """One line a profile, for command-line help: ``name: what it draws``."""
    return "; ".join(f"{name}: {cls.help}" for name, cls in DELAY_PROFILES.items())
