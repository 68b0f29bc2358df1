"""The before/after figure of a diagnosis (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

from jitterloop.analysis.diagnose.result import Diagnosis

__all__ = ["plot_diagnosis"]


def plot_diagnosis(d: Diagnosis, path) -> Path:
    """Write a PNG: data, nominal and augmented free runs; residuals before/after.

    The fits in the legend are the held-out fits of the blocked
    cross-validation (every block judged by the model fitted on the other
    fold); the located windows are shaded on the residual panel.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True, constrained_layout=True)
    t = d.t
    ax1.plot(t, d.y, ".", ms=2.5, color="0.35", label="recorded y")
    ax1.plot(t, d.y_nominal, lw=1.2, color="tab:red", label=f"nominal (held-out fit {d.fit_before:.1f} %)")
    chosen = d.chosen or ((d.effect, d.parameters),)
    names = " + ".join(name for name, _ in chosen)
    if d.mismatch:
        ax1.plot(t, d.y_augmented, lw=1.2, color="tab:blue",
                 label=f"nominal + {names} (held-out fit {d.fit_after:.1f} %)")
    ax1.set_ylabel("y")
    ax1.legend(loc="best", fontsize=8)
    params = ", ".join(f"{k}={v:.3g}" for _, ps in chosen for k, v in ps.items())
    ax1.set_title(f"diagnosis: {names}" + (f" ({params})" if params else "")
                  + "   (fits: blocked cross-validation, held out)")
    ax2.plot(t, d.y - d.y_nominal, lw=0.8, color="tab:red", label="residual, nominal")
    if d.mismatch:
        ax2.plot(t, d.y - d.y_augmented, lw=0.8, color="tab:blue", label="residual, augmented")
    for w in d.located:
        ax2.axvspan(w.t_start, w.t_end, color="tab:orange", alpha=0.15)
    ax2.axhline(0.0, color="0.5", lw=0.5)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("y - yhat")
    ax2.legend(loc="best", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
