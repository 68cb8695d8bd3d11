"""Steady-state benchmark: the periodic exact planner, fleet sizing, year-round sizing.

    .venv/bin/python bench/bench_steady.py [--sizes 17,20,21,22,24,26,28,30] [--time-limit 60]
        [--months-scenario FILE] [--skip-months] [--json FILE]

(1) steady-state exact planner (``uav-twin plan --periodic``, 2 Wh bins) on the default scenario for
    each N: status, wall time, objective, the proven bound and gap, and greedy's steady state beside it;
(2) ``uav-twin size`` on the default scenario: wall time, one-day and perpetual fleet;
(3) ``uav-twin size --months 1-12`` at the site (clear sky; ``--months-scenario``, default a 2.5 m^2
    panel: with the paper's 1 m^2 no fleet runs forever on clear-sky sun): wall time and the table.
Timings on the shared 2-core machine are noisy: compare within one run.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from uav_twin.policies.common.problem import make_problem
from uav_twin.policies.exact import solve_exact
from uav_twin.policies.planners import default_mapping, make_schedule
from uav_twin.policies.sizing import size_fleet
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import load_scenario

BIG_PANEL = '[solar]\npanel_area = 2.5\nmodel = "clearsky"\n[site]\ntimezone = "America/New_York"\n'


def periodic_rows(sizes: list[int], time_limit: float) -> list[dict]:
    rows = []
    mapping = default_mapping(17)[0]
    for n in sizes:
        s = load_scenario(None).override(**{"fleet.n_uavs": n})
        prob = make_problem(s, mapping)
        t0 = time.perf_counter()
        res = solve_exact(prob, periodic=True, time_limit=time_limit, explain=False)
        row = {
            "n": n,
            "status": res.status,
            "time_s": round(time.perf_counter() - t0, 1),
            "objective": res.objective,
            "bound": res.bound,
            "gap": res.gap,
        }
        try:
            _, info = make_schedule("greedy", s, mapping, periodic=True)
            row["greedy"] = info["objective"]
        except UavTwinError:
            row["greedy"] = None
        rows.append(row)
        gap = f"{row['gap']:.2%}" if row["gap"] is not None else "-"
        obj = f"{row['objective']:.1f}" if row["objective"] is not None else "-"
        greedy = f"{row['greedy']:.1f}" if row["greedy"] is not None else "none"
        head = f"N = {n:2d}: {res.status:16s} {row['time_s']:6.1f} s"
        print(f"{head}  objective {obj:>8}  gap {gap:>6}  greedy {greedy}", flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="17,20,21,22,24,26,28,30")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--months-scenario")
    ap.add_argument("--skip-months", action="store_true")
    ap.add_argument("--json")
    a = ap.parse_args()
    out: dict = {}
    print("== steady-state exact planner, default scenario, 2 Wh bins")
    out["periodic"] = periodic_rows([int(x) for x in a.sizes.split(",")], a.time_limit)
    print("== uav-twin size (default scenario)")
    t0 = time.perf_counter()
    res = size_fleet(load_scenario(None), default_mapping(17)[0])
    out["size"] = {
        "wall_s": round(time.perf_counter() - t0, 1),
        "one_day": res.one_day,
        "perpetual": res.perpetual,
    }
    wall = out["size"]["wall_s"]
    print(
        f"one day {res.one_day}, perpetual {res.perpetual}: {wall} s, {len(res.rows)} sizes tried", flush=True
    )
    if not a.skip_months:
        print("== uav-twin size --months 1-12")
        with tempfile.TemporaryDirectory() as tmp:
            scen = a.months_scenario or str(Path(tmp) / "panel.toml")
            if not a.months_scenario:
                Path(scen).write_text(BIG_PANEL)
            argv = [sys.executable, "-m", "uav_twin", "size", "--scenario", scen, "--months", "1-12"]
            argv += ["--json", "--figure", str(Path(tmp) / "months.png")]
            t0 = time.perf_counter()
            r = subprocess.run(argv, capture_output=True, text=True, check=True)
            wall = time.perf_counter() - t0
            months = json.loads(r.stdout)["months"]
        out["months"] = {"wall_s": round(wall, 1), "rows": months}
        for m in months:
            print(f"  {m['date']}: perpetual {m['perpetual']}, harvest {m['harvest_wh_per_uav']:.0f} Wh/UAV")
        print(f"year: {wall:.1f} s")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
