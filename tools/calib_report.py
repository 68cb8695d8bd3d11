"""The fit report of ``uav-twin calibrate --report``: measured against modelled power over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uav_twin.tools.calibrate import Fit, phase_table

COLOURS = {"ground": "#9e9e9e", "climb": "#d62728", "descent": "#1f77b4", "level": "#2ca02c"}
MAX_PANELS = 6  # vehicles drawn over time (the per-phase bars count every vehicle)
HOVER_COLOURS = ("#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")


def _colour(name: str, hovers: list[str]) -> str:
    if name.startswith("hover"):
        return HOVER_COLOURS[hovers.index(name) % len(HOVER_COLOURS)]
    return COLOURS.get(name, "#000000")


def write_report(fit: Fit, out: Path) -> Path:
    """One panel per flight, the first :data:`MAX_PANELS` (measured power as dots coloured by
    phase, the fitted model as a line, altitude on the right axis), and a bar panel of each phase's
    mean measured and modelled power."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(len(fit.flights), MAX_PANELS)
    fig, axes = plt.subplots(n + 1, 1, figsize=(11, 3.2 * n + 3.2), squeeze=False)
    hovers = sorted({p for ph in fit.phases for p in ph.name if p.startswith("hover")}, key=_hover_alt)
    longest = max(float(f.t_s[-1]) for f in fit.flights)
    unit, per = ("s", 1.0) if longest < 600 else ("min", 60.0) if longest < 3 * 3600 else ("h", 3600.0)
    shown = zip(fit.flights[:n], fit.phases[:n], fit.modelled()[:n], strict=True)
    for ax, (f, ph, mod) in zip(axes[:-1, 0], shown, strict=True):
        t_h = f.t_s / per
        names = np.asarray(ph.name)
        for name in dict.fromkeys(ph.name):
            sel = names == name
            ax.scatter(t_h[sel], f.power_w[sel], s=6, color=_colour(name, hovers), label=f"{name} (measured)")
        ax.plot(t_h, mod, color="black", lw=0.8, label="fitted model")
        ax.set_ylabel("power, W")
        more = (
            f" ({n} of {len(fit.flights)} vehicles shown)"
            if len(fit.flights) > n and ax is axes[0, 0]
            else ""
        )
        ax.set_title(f"{f.name}: measured (dots, by phase) and fitted model (line){more}", fontsize=10)
        alt = ax.twinx()
        alt.plot(t_h, f.alt_m, color="#607d8b", lw=0.6, ls=":")
        alt.set_ylabel("altitude above start, m", color="#607d8b")
        ax.legend(fontsize=7, loc="upper right", ncol=2, markerscale=2)
    axes[-2, 0].set_xlabel(f"time since the log's start, {unit}")
    _bars(axes[-1, 0], fit, hovers)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _hover_alt(name: str) -> float:
    return float(name.split()[1])


def _bars(ax, fit: Fit, hovers: list[str]) -> None:
    rows = [r for r in phase_table(fit) if r["phase"] != "ground"]
    x = np.arange(len(rows))
    cols = [_colour(r["phase"], hovers) for r in rows]
    ax.bar(x - 0.2, [r["measured_w"] for r in rows], 0.4, color=cols, label="measured (mean)")
    ax.bar(
        x + 0.2, [r["model_w"] for r in rows], 0.4, color=cols, alpha=0.45, hatch="//", label="model (mean)"
    )
    ax.set_xticks(x, [f"{r['phase']}\nresidual {r['residual_w']:+.1f} W" for r in rows], fontsize=8)
    ax.set_ylabel("power, W")
    fitted = ", ".join(f"{k} = {v:.4g} ± {fit.sigma[k]:.2g}" for k, v in fit.values.items())
    ax.set_title(f"per phase: measured (solid) and model (hatched); fitted {fitted}", fontsize=9)
    ax.legend(fontsize=8)
