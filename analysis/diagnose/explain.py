"""Plain-words explanation of a diagnosis."""

from __future__ import annotations

__all__ = ["explain"]

_WHAT = {
    "variable_delay": "a variable sampling-to-actuation delay (each command applied a random time after its sample, the paper's effect)",
    "dead_time": "a constant dead time between command and actuation",
    "saturation": "actuator saturation (the applied input is clipped)",
    "dead_zone": "an actuator dead zone (small commands do nothing)",
    "backlash": "backlash (play) between command and actuator",
    "coulomb_friction": "Coulomb friction opposing the velocity at the plant input",
    "quantization": "quantisation of the measured output",
    "actuator_lag": "unmodelled first-order actuator dynamics in series",
    "gain_mismatch": "a wrong static gain",
    "sensor_offset": "a constant sensor offset",
    "packet_loss": "lost actuation messages (the actuator holds its last value)",
    "output_saturation": "a hard limit on the measured output",
    "static_output_nonlinearity": "a curved (quadratic) static output characteristic",
}

_SIGNAL = {
    "u": "the input u",
    "du": "the input increments u(k) - u(k-1)",
    "sign_u": "the sign of u",
    "abs_u": "the size |u|",
    "y_level": "the output level",
    "y_velocity": "the output velocity",
    "grid": "the sampling grid",
}


def _size(effect: str, p: dict, h: float) -> str:
    if effect == "variable_delay":
        return f"mean delay {p['tau_mean']:.4g} s = {p['tau_mean'] / h:.2f} h"
    if effect == "dead_time":
        return f"delay {p['delay']:.4g} s = {p['delay'] / h:.2f} h"
    if effect == "saturation":
        return f"limits [{p['u_min']:.4g}, {p['u_max']:.4g}]"
    if effect == "gain_mismatch":
        return f"true gain {p['gain_ratio']:.3g} times the nominal"
    if effect == "packet_loss":
        return f"about {100 * p['loss_rate']:.1f} % of commands lost"
    return ", ".join(f"{k} = {v:.4g}" for k, v in p.items())


def explain(effect, params, fit_before, fit_after, evidence, located, h, best_rejected=None) -> str:
    """The ``explanation`` string of ``OUT.json``."""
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
        if r.white and r.independent:
            return (f"No mismatch beyond the noise: no candidate effect improves the held-out fit "
                    f"({fit_before:.1f} %) enough to pay for its parameters; {test}.{extra}")
        return (f"No effect of the vocabulary explains the mismatch: none improves the held-out fit "
                f"({fit_before:.1f} %) enough to pay for its parameters, yet {test}, so structure remains "
                f"unexplained (model order or a physics outside the library){where}.{extra}")
    text = (f"The nominal model leaves out {_WHAT.get(effect, effect)}: {_size(effect, params, h)}. "
            f"Evidence: {test}; {follows}{where}. Adding it raises the held-out fit from {fit_before:.1f} % "
            f"to {fit_after:.1f} %.")
    if effect == "variable_delay":
        text += (f" The output error's variance grows with du^2 (Breusch-Pagan p = {evidence.hetero_p:.2g}), which a "
                 "constant delay would not do; the augmented model is model 2's fractional dead-time at the mean delay.")
    if effect == "quantization":
        text += f" The measured values lie on a lattice of step {params['step']:.4g}."
    if effect == "packet_loss":
        text += (" The rate is re-estimated on the whole record after selection; the fit after is the held-out "
                 "fit of the estimation-half model.")
    return text
