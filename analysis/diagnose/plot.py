"""The before/after figure of a diagnosis (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

from jitterloop.analysis.diagnose.result import Diagnosis

__all__ = ["plot_diagnosis"]


def plot_diagnosis(d: Diagnosis, path) -> Path:
    """Write a PNG: data, nominal and augmented free runs; residuals before/after.

    The held-out half (where ``fit_before`` and ``fit_after`` are measured) is
    shaded; the located windows are marked on the residual panel.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True, constrained_layout=True)
    t = d.t
    ax1.plot(t, d.y, ".", ms=2.5, color="0.35", label="recorded y")
    ax1.plot(t, d.y_nominal, lw=1.2, color="tab:red", label=f"nominal (held-out fit {d.fit_before:.1f} %)")
    if d.mismatch:
        ax1.plot(t, d.y_augmented, lw=1.2, color="tab:blue",
                 label=f"nominal + {d.effect} (held-out fit {d.fit_after:.1f} %)")
    tv = t[d.val_start] if 0 < d.val_start < t.size else t[0]
    for ax in (ax1, ax2):
        ax.axvspan(tv, t[-1], color="0.92", zorder=0)
    ax1.set_ylabel("y")
    ax1.legend(loc="best", fontsize=8)
    params = ", ".join(f"{k}={v:.3g}" for k, v in d.parameters.items())
    ax1.set_title(f"diagnosis: {d.effect}" + (f" ({params})" if params else "") + "   (shaded: held-out half)")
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
