"""Diagnosis hooks of ``variable_delay`` (:class:`jitterloop.plant.effects.VariableDelay`).

Its mean model is model 2's fractional dead-time ``tau_mean < h`` (eq.
8-11), fitted like a dead time; what tells it from a constant dead time is
the delay-variation evidence (:mod:`jitterloop.analysis.diagnose.select`):
without it the candidate is ruled out, with it the candidate gets
``TIE ln(n_eff)`` added to its score.
"""

from __future__ import annotations

import numpy as np

from jitterloop.plant.effects import DeadTime, VariableDelay

from jitterloop.analysis.diagnose.effects.base import DiagnosisEffect, EvidenceContext, Fitted, register, scalar_fit
from jitterloop.analysis.diagnose.select import HETERO_P, TIE

__all__ = ["VariableDelayHooks"]


class VariableDelayHooks(DiagnosisEffect):
    """A random sampling-to-actuation delay below one period."""

    name = "variable_delay"
    what = ("a variable sampling-to-actuation delay (each command applied a random time after its sample, "
            "the paper's effect)")
    delay_evidence = True

    def fit(self, seg):
        h = seg.h
        grid = h * np.arange(0, 1, 1 / 16)
        top = np.nextafter(h, 0)
        tau = min(scalar_fit(seg, lambda v: (VariableDelay(min(max(v, 0.0), top)),), grid), top)
        return Fitted(self.name, {"tau_mean": tau}, (VariableDelay(tau),), 1)

    def delay_of(self, fitted):
        return fitted.parameters["tau_mean"]

    def evidence(self, fitted, ctx: EvidenceContext):
        if ctx.hetero_p >= HETERO_P:
            return False, ("no delay variation: the output error's variance does not grow with du^2 "
                           f"(p = {ctx.hetero_p:.2g})")
        return True, ""

    def bonus(self, ctx: EvidenceContext):
        # the delay-variation evidence (output error variance growing with du^2) is worth TIE ln(n_eff): a
        # short lag fits like a short delay, and this decides near ties
        return TIE * float(np.log(ctx.n_eff))

    def size(self, p, h):
        return f"mean delay {p['tau_mean']:.4g} s = {p['tau_mean'] / h:.2f} h"

    def remark(self, params, evidence):
        return (f" The output error's variance grows with du^2 (Breusch-Pagan p = {evidence.hetero_p:.2g}), which a "
                "constant delay would not do; the augmented model is model 2's fractional dead-time at the mean delay.")

    def case_parameters(self, m, h, su, sy, sign):
        return {"tau_mean": h * (0.15 + 0.35 * m)}


register(VariableDelayHooks())
