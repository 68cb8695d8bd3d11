"""The replay's PNG plots of a day (:func:`write_plots`): battery, levels, serving, harvest."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uav_twin.twin.model.evaluate import min_serving
from uav_twin.twin.model.io import atomic_write_bytes

if TYPE_CHECKING:
    from uav_twin.tools.replay_read import Replay


def write_plots(rep: Replay, out_dir: str | Path) -> list[Path]:
    """battery.png, levels.png, serving.png, harvest.png in ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for name, draw in (
        ("battery.png", _battery),
        ("levels.png", _levels),
        ("serving.png", _serving),
        ("harvest.png", _harvest),
    ):
        fig = draw(plt, rep)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        atomic_write_bytes(out / name, buf.getvalue())
        files.append(out / name)
    return files


def fleet_colors(plt: Any, n: int) -> list[Any]:
    """``n`` colours that keep the UAVs apart: tab10 up to 10, tab20 up to 20, then a continuous map."""
    if n <= 10:
        return [plt.get_cmap("tab10")(i) for i in range(n)]
    if n <= 20:
        return [plt.get_cmap("tab20")(i) for i in range(n)]
    return [plt.get_cmap("turbo")(0.05 + 0.9 * i / (n - 1)) for i in range(n)]


def _hours_shown(rep: Replay) -> tuple[float, float]:
    """The x range of the time plots (hours): the flown window's hours, its lead before them included."""
    hours = rep.summary["hours"]
    lo, hi = float(hours[0]["hour"]), float(hours[-1]["hour"] + 1)
    firsts = [ser.t[0] for ser in rep.day.alt if ser.t]
    if lo > 0 and firsts:
        lo = max(0.0, min(lo, np.floor(min(firsts) / 3600.0 * 4) / 4))  # the lead, to a quarter hour
    return lo, hi


def _battery(plt: Any, rep: Replay) -> Any:
    """Each UAV's battery (Wh) over the day, measured (lines) against the plan's hour ends (dots)."""
    plan, day, s = rep.plan, rep.day, rep.plan.scenario
    T, N = plan.n_hours, plan.n_uavs
    fig, ax = plt.subplots(figsize=(11, 5))
    pred = np.asarray(plan.predicted.get("battery_wh") or plan.evaluate().battery_end_wh)
    colors = fleet_colors(plt, N)
    for i in range(N):
        ser = day.battery_series(i)
        ax.plot(np.asarray(ser.t) / 3600.0, ser.v, lw=1.0, color=colors[i], label=f"uav{i}")
        ax.plot(np.arange(1, T + 1), pred[:, i], "o", ms=3, color=colors[i], alpha=0.6)
    ax.set(
        xlabel=s.site.hour_label,
        ylabel="battery, Wh",
        title="Battery per UAV (lines: measured; dots: plan)",
        xlim=_hours_shown(rep),
        ylim=(0, s.battery.capacity_wh * 1.05),
    )
    ax.grid(alpha=0.3)
    if N <= 20:
        ax.legend(ncol=min(N, 9), fontsize=7, loc="lower left")
    return fig


def _levels(plt: Any, rep: Replay) -> Any:
    """Each UAV's altitude above home (m, UAV i offset by 8 i m) over the day, with the levels."""
    plan, day, s = rep.plan, rep.day, rep.plan.scenario
    fig, ax = plt.subplots(figsize=(11, 5))
    colors = fleet_colors(plt, plan.n_uavs)
    for i in range(plan.n_uavs):
        ser = day.alt[i]
        ax.plot(
            np.asarray(ser.t) / 3600.0, np.asarray(ser.v) + i * 8.0, lw=1.0, color=colors[i], label=f"uav{i}"
        )
    for h in s.heights:
        ax.axhline(h, color="k", lw=0.5, ls=":")
    ax.set(
        xlabel=s.site.hour_label,
        ylabel="altitude above home, m (uav i offset by 8 i m)",
        title="Level of every UAV (ground / serve / charge)",
        xlim=_hours_shown(rep),
    )
    ax.grid(alpha=0.3)
    return fig


def _serving(plt: Any, rep: Replay) -> Any:
    """UAVs serving at each hour's end (measured, planned) against the minimum for the service floor."""
    plan, s = rep.plan, rep.plan.scenario
    hours = rep.summary["hours"]  # the flown window's
    fig, ax = plt.subplots(figsize=(11, 4))
    x = np.array([h["hour"] for h in hours])
    ax.bar(x, [h["n_serving"] for h in hours], color="tab:blue", label="serving (measured, end of hour)")
    mins = min_serving(plan.served_users, plan.total_users, s.service.p_min)[x]
    ax.step(
        np.append(x, x[-1] + 1) - 0.5,
        np.append(mins, mins[-1]),
        where="post",
        color="tab:red",
        label=f"minimum for {s.service.p_min:.0%} service",
    )
    ax.plot(x, [h["n_serving_planned"] for h in hours], "k.", label="planned")
    ax.set(xlabel=s.site.hour_label, ylabel="UAVs", title="Serving UAVs per hour against the minimum")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    return fig


def _harvest(plt: Any, rep: Replay) -> Any:
    """The fleet's harvest (measured, planned) and consumption (measured) per hour, Wh."""
    hours = rep.summary["hours"]
    fig, ax = plt.subplots(figsize=(11, 4))
    x = np.array([h["hour"] for h in hours])
    ax.bar(x - 0.2, [h["harvest_wh"] or 0.0 for h in hours], 0.4, label="harvest, measured")
    ax.bar(x + 0.2, [h["harvest_wh_predicted"] or 0.0 for h in hours], 0.4, label="harvest, plan")
    ax.plot(x, [h["consumption_wh"] or 0.0 for h in hours], "k.-", lw=0.8, label="consumption, measured")
    ax.set(
        xlabel=rep.plan.scenario.site.hour_label,
        ylabel="Wh (fleet)",
        title="Harvest and consumption per hour",
    )
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    return fig
