"""``uav-twin size --months A-B``: the perpetual fleet size through the year at the site."""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any


def parse_months(text: str) -> list[int]:
    """``'1-12'`` / ``'6'`` -> months; UavTwinError (one line) outside 1..12."""
    from uav_twin.twin.model.errors import UavTwinError

    a, _, b = text.partition("-")
    try:
        lo, hi = int(a), int(b or a)
    except ValueError:
        raise UavTwinError(f"--months: expected A-B with months 1..12, got {text!r}") from None
    if not (1 <= lo <= hi <= 12):
        raise UavTwinError(f"--months: expected A-B with 1 <= A <= B <= 12, got {text!r}")
    return list(range(lo, hi + 1))


def month_row(scenario: Any, mapping: Any, month: int, max_uavs: int) -> dict[str, Any]:
    """One representative day (the 15th) of ``month``: perpetual fleet, daily harvest per UAV, objective."""
    import numpy as np

    from uav_twin.policies.sizing import best_objective, smallest_fleet
    from uav_twin.twin.model import physics

    year = scenario.site.date[:4]
    s = scenario.override(**{"site.date": f"{year}-{month:02d}-15", "solar.model": "clearsky"})
    tab = physics.transition_table(s)
    harvest = float(tab.harvest_wh[:, physics.CHARGE, physics.CHARGE].sum())
    row: dict[str, Any] = {"month": month, "date": s.site.date, "harvest_wh_per_uav": round(harvest, 1)}
    if not physics.charging_pays(s, tab).any():
        peak = float(physics.harvest_power(s, np.linspace(0.0, 24.0, 1441)).max())
        row.update(
            perpetual=None,
            objective=None,
            why=f"peak harvest {peak:.0f} W never beats hover {tab.hold_w[2]:.0f} W",
        )
        return row
    n, rows = smallest_fleet(s, mapping, True, max_uavs=max_uavs, objectives=False, explain=False)
    best = next((r for r in rows if r.n_uavs == n), None)
    row.update(perpetual=n, objective=None if best is None else best_objective(s, mapping, best))
    if n is None:
        row["why"] = f"no steady state up to {max_uavs} UAVs"
    return row


def figure(rows: list[dict[str, Any]], site: Any) -> bytes:
    """Bars: the perpetual fleet per month; line: the daily harvest per UAV (PNG bytes)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    months = [r["month"] for r in rows]
    fig, ax = plt.subplots(figsize=(8, 4.2))
    sizes = [r["perpetual"] or 0 for r in rows]
    bars = ax.bar(months, sizes, color=["tab:blue" if r["perpetual"] else "lightgray" for r in rows])
    for b, r in zip(bars, rows, strict=True):
        ax.annotate(
            str(r["perpetual"]) if r["perpetual"] else "none",
            (b.get_x() + b.get_width() / 2, b.get_height()),
            ha="center",
            va="bottom",
            fontsize=8,
        )
    ax.set_xlabel("month (the 15th)")
    ax.set_ylabel("perpetual fleet, UAVs")
    ax.set_xticks(range(1, 13))
    ax.set_xlim(0.4, 12.6)
    ax.set_ylim(0, max(4, *sizes) * 1.15)  # a month without a steady state is a grey 'none', not a scale
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax2 = ax.twinx()
    ax2.plot(months, [r["harvest_wh_per_uav"] for r in rows], "o-", color="tab:orange")
    ax2.set_ylabel("clear-sky harvest per UAV at H_Chg, Wh/day", color="tab:orange")
    ax.set_title(f"Steady-state fleet through the year at {site.origin_lat:.2f}, {site.origin_lon:.2f}")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def run_months(args: argparse.Namespace) -> int:
    from uav_twin.commands.plan import load_inputs
    from uav_twin.twin.model.io import atomic_write_bytes

    months = parse_months(args.months)
    scenario, mapping, _ = load_inputs(args)
    rows = []
    workers = max(1, min(len(months), os.cpu_count() or 1))
    with ProcessPoolExecutor(workers) as pool:  # one month per core
        jobs = {m: pool.submit(month_row, scenario, mapping, m, args.max_uavs) for m in months}
        for m in months:
            rows.append(jobs[m].result())
            r = rows[-1]
            if args.json:
                continue
            n = r["perpetual"] if r["perpetual"] is not None else "none"
            obj = f"{r['objective']:9.1f}" if r.get("objective") is not None else f"{'-':>9}"
            harvest = f"harvest {r['harvest_wh_per_uav']:7.1f} Wh/UAV"
            line = f"{r['date']}  perpetual {n!s:>4}  {harvest}  objective {obj}"
            print(f"{line}  {r.get('why', '')}".rstrip(), flush=True)
    out = Path(args.figure or "size-months.png")
    atomic_write_bytes(out, figure(rows, scenario.site))
    if args.json:
        print(json.dumps({"months": rows, "figure": str(out)}, indent=1))
    else:
        print(f"figure -> {out}", file=sys.stderr)
    return 0
