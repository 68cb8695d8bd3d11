"""P2 figures: one hour's users, coverage disks and served/unserved users; served-vs-M curves.

    .venv/bin/python tools/p2_figures.py [--scenario FILE] [--mapping FILE] [--hour H] --out DIR

(or ``uav-twin p2 ... --figures DIR``).  Writes ``p2_hour<H>.png`` and ``p2_curves.png``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from uav_twin.twin.model.mapping import ServiceMap, load_mapping
from uav_twin.twin.model.radio import RadioModel, associate
from uav_twin.twin.model.scenario import Scenario, load_scenario


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def hour_figure(scenario: Scenario, mapping: ServiceMap, hour: int, m: int | None, path: str | Path) -> Path:
    """Users of ``hour``, the m coverage disks of the mapping's waypoints, served (by UAV) / unserved."""
    from matplotlib.patches import Circle

    from uav_twin.policies.p2.users import hotspot_centres, hour_users

    plt = _mpl()
    from uav_twin.twin.model.evaluate import min_serving

    model = RadioModel.from_scenario(scenario)
    users = hour_users(scenario, hour)
    if m is None:
        k = int(min_serving(mapping.served_array()[hour : hour + 1], [mapping.total_users[hour]], 0.85)[0])
        m = k if k > 0 else min(mapping.max_uavs, 1)
    P = np.asarray(mapping.waypoints[hour][m], dtype=float).reshape(-1, 2)
    a = associate(users, P, model)
    fig, ax = plt.subplots(figsize=(7, 7))
    h = model.half_area_m
    ax.add_patch(plt.Rectangle((-h, -h), 2 * h, 2 * h, fill=False, lw=1, color="k"))
    cmap = plt.get_cmap("tab20")
    for i, (x, y) in enumerate(P):
        ax.add_patch(Circle((x, y), model.coverage_radius_m, alpha=0.12, color=cmap(i % 20)))
        ax.add_patch(Circle((x, y), model.coverage_radius_m, fill=False, lw=1, color=cmap(i % 20)))
        sel = a.uav == i
        ax.scatter(users[sel, 0], users[sel, 1], s=6, color=cmap(i % 20))
        ax.plot(x, y, marker="^", ms=10, color=cmap(i % 20), mec="k")
    uns = a.uav < 0
    ax.scatter(users[uns, 0], users[uns, 1], s=10, marker="x", color="r", label=f"unserved ({uns.sum()})")
    c = hotspot_centres(scenario, hour)
    if len(c):
        ax.scatter(c[:, 0], c[:, 1], s=60, marker="+", color="k", label="hotspot centres")
    ax.set_xlim(-h - 50, h + 50)
    ax.set_ylim(-h - 50, h + 50)
    ax.set_aspect("equal")
    ax.set_xlabel("east of origin (m)")
    ax.set_ylabel("north of origin (m)")
    ax.set_title(
        f"hour {hour}: {len(users)} users, m = {m} UAVs, served {int(a.served)} "
        f"({100 * int(a.served) / max(1, len(users)):.1f} %)"
    )
    ax.legend(loc="upper right", fontsize=8)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def curves_figure(mapping: ServiceMap, path: str | Path, p_min: float = 0.85) -> Path:
    """Served users vs number of serving UAVs, one curve per hour with users; p_min marked."""
    plt = _mpl()
    A = mapping.served_array()
    fig, ax = plt.subplots(figsize=(9, 5.5))
    cmap = plt.get_cmap("viridis")
    ms = np.arange(A.shape[1])
    for t, tot in enumerate(mapping.total_users):
        if tot <= 0:
            continue
        col = cmap(t / max(1, mapping.n_hours - 1))
        ax.plot(ms, A[t], marker="o", ms=3, color=col, label=f"{t:02d}h ({tot})")
        ok = np.nonzero(A[t] >= p_min * tot - 1e-9)[0]
        if ok.size:
            ax.plot(ok[0], A[t, ok[0]], marker="*", ms=12, color=col, mec="k")
    ax.set_xticks(ms)
    ax.set_xlabel("serving UAVs m")
    ax.set_ylabel("served users")
    ax.set_title(f"P2 mapping: served users vs m per hour (star: first m reaching {p_min:.0%})")
    ax.grid(alpha=0.3)
    ax.legend(ncol=2, fontsize=7, loc="lower right")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def write_figures(
    scenario: Scenario, mapping: ServiceMap, out_dir: str | Path, hour: int | None = None
) -> list[Path]:
    """Both figures into ``out_dir``; ``hour`` defaults to the busiest hour."""
    from uav_twin.twin.model.errors import UavTwinError

    if hour is None:
        hour = int(np.argmax(mapping.total_users))
    if not 0 <= hour < mapping.n_hours:
        raise UavTwinError(f"--hour: expected 0..{mapping.n_hours - 1}, got {hour}")
    d = Path(out_dir)
    return [
        hour_figure(scenario, mapping, hour, None, d / f"p2_hour{hour:02d}.png"),
        curves_figure(mapping, d / "p2_curves.png", scenario.service.p_min),
    ]


def main(argv: list[str] | None = None) -> int:
    from uav_twin.twin.model.errors import UavTwinError

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario")
    ap.add_argument("--mapping", help="mapping .json (default: the shipped default mapping)")
    ap.add_argument("--hour", type=int)
    ap.add_argument("--out", required=True, help="folder for the PNGs")
    args = ap.parse_args(argv)
    try:
        s = load_scenario(args.scenario)
        if args.mapping:
            mp = load_mapping(args.mapping)
        else:
            from uav_twin.policies.p2 import default_mapping

            mp = default_mapping()
        for p in write_figures(s, mp, args.out, args.hour):
            print(f"wrote {p}")
    except UavTwinError as err:
        print(f"p2_figures: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
