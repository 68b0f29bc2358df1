"""Plain-words explanation of a diagnosis.

The words for each effect (what it is, its size, a remark on its evidence)
come from its hooks in :mod:`jitterloop.analysis.diagnose.effects`.
"""

from __future__ import annotations

from jitterloop.analysis.diagnose.effects import registered

__all__ = ["explain"]

_SIGNAL = {
    "u": "the input u",
    "du": "the input increments u(k) - u(k-1)",
    "sign_u": "the sign of u",
    "abs_u": "the size |u|",
    "y_level": "the output level",
    "y_velocity": "the output velocity",
    "grid": "the sampling grid",
}


def _rejected(implausible) -> str:
    if not implausible:
        return ""
    parts = "; ".join(f"{name} ({why})" for name, why in implausible)
    return f" Rejected as not physical although they fit better: {parts}."


def _still(unexplained, after: str) -> str:
    if not unexplained:
        return ""
    fails = []
    if not unexplained["white"]:
        fails.append(f"not white ({unexplained['acf_outside']} of 25 autocorrelation lags outside the 99 % band)")
    if not unexplained["independent"]:
        fails.append(f"correlated with the input ({unexplained['xcf_outside']} of 51 lags outside)")
    text = f" Still unexplained: the residual of the {after} is {' and '.join(fails)}"
    terms = unexplained.get("terms") or []
    if terms:
        named = ", then ".join(f"{t['term']} ({100 * t['err']:.0f} % of the rest)" for t in terms)
        text += f"; the strongest missing term at the plant input (sparse regression, FROLS) is {named}"
    return text + "."


def explain(effect, params, fit_before, fit_after, evidence, located, h, best_rejected=None, implausible=(),
            unexplained=None) -> str:
    """The ``explanation`` string of ``OUT.json``.

    ``implausible`` lists ``(effect, reason)`` of candidates that scored but
    whose parameters no physical system has; they are named as rejected.
    ``unexplained`` (the ``OUT.json`` object) says what the model's residual
    still fails and which missing term would explain most of it.
    """
    r = evidence.resid
    test = (
        f"the nominal residual is {'white' if r.white else 'not white'} ({r.acf_outside} of 25 autocorrelation lags "
        f"outside the 99 % band) and {'independent of' if r.independent else 'correlated with'} the input "
        f"({r.xcf_outside} of 51 cross-correlation lags outside)"
    )
    corr = sorted(evidence.correlations.items(), key=lambda kv: -abs(kv[1][0]))
    top = corr[0]
    follows = f"the whitened residual follows {_SIGNAL[top[0]]} most (r = {top[1][0]:+.2f} at lag {top[1][1]})"
    where = ""
    if located:
        w = located[0]
        where = f"; {100 * w.share:.0f} % of its energy lies in t = {w.t_start:.4g}..{w.t_end:.4g} s"
    if effect == "none":
        extra = ""
        if best_rejected is not None:
            extra = (f" The best candidate, {best_rejected.effect}, reaches {best_rejected.fit:.1f} % on held-out data, "
                     "not more than the noise explains.")
        extra += _rejected(implausible)
        if unexplained and unexplained.get("terms"):
            t = unexplained["terms"][0]
            extra += (f" The strongest missing term at the plant input (sparse regression, FROLS) is {t['term']} "
                      f"({100 * t['err']:.0f} % of the residual).")
        if r.white and r.independent:
            return (f"No mismatch beyond the noise: no candidate effect improves the held-out fit "
                    f"({fit_before:.1f} %) enough to pay for its parameters; {test}.{extra}")
        return (f"No effect of the vocabulary explains the mismatch: none improves the held-out fit "
                f"({fit_before:.1f} %) enough to pay for its parameters, yet {test}, so structure remains "
                f"unexplained (model order or a physics outside the library){where}.{extra}")
    hooks = registered(effect)
    text = (f"The nominal model leaves out {hooks.what or effect}: {hooks.size(params, h)}. "
            f"Evidence: {test}; {follows}{where}. Adding it raises the held-out fit from {fit_before:.1f} % "
            f"to {fit_after:.1f} %.")
    text += hooks.remark(params, evidence)
    text += _rejected(implausible)
    text += _still(unexplained, "augmented model")
    return text
