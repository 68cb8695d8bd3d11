"""Steady-state benchmark: the periodic exact planner, fleet sizing, year-round sizing.

    .venv/bin/python bench/bench_steady.py [--sizes 17,20,21,22,24,26,28,30] [--time-limit 60]
        [--rollout] [--ddpg DIR ...] [--months-scenario FILE] [--skip-months] [--json FILE]

(1) steady-state exact planner (``uav-twin plan --periodic``, 2 Wh bins) on the default scenario for
    each N: status, wall time, objective, the proven bound and gap, and greedy's steady state beside it
    (``--rollout``: the rollout planner's too, from greedy's steady start under the end target, with
    its wall time; ``--ddpg DIR``: each trained actor's (a folder, or ``steady`` / ``family`` for a
    shipped one), at the fleet size it was trained for, with its plan time), as shares of exact's;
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

from uav_twin.policies.actor.model import load_meta
from uav_twin.policies.common.problem import make_problem
from uav_twin.policies.exact import solve_exact
from uav_twin.policies.planners import default_mapping, make_schedule, model_folder
from uav_twin.policies.sizing import size_fleet
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import load_scenario

BIG_PANEL = '[solar]\npanel_area = 2.5\nmodel = "clearsky"\n[site]\ntimezone = "America/New_York"\n'


def _periodic(policy: str, s, mapping, **kw) -> tuple[float | None, float]:
    """(a planner's steady-state objective or None where it finds none, wall s)."""
    t0 = time.perf_counter()
    try:
        _, info = make_schedule(policy, s, mapping, periodic=True, **kw)
        return info["objective"], time.perf_counter() - t0
    except UavTwinError:
        return None, time.perf_counter() - t0


def periodic_rows(sizes: list[int], time_limit: float, rollout: bool = False, ddpg: tuple = ()) -> list[dict]:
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
        row["greedy"] = _periodic("greedy", s, mapping)[0]
        if rollout:
            row["rollout"], row["rollout_s"] = _periodic("rollout", s, mapping)
        for model in ddpg:
            if load_meta(model_folder(model)).n_uavs == n:
                obj, wall = _periodic("ddpg", s, mapping, model=model)
                row.setdefault("ddpg", {})[str(model)] = obj
                row.setdefault("ddpg_s", {})[str(model)] = round(wall, 3)
        rows.append(row)
        gap = f"{row['gap']:.2%}" if row["gap"] is not None else "-"
        obj = f"{row['objective']:.1f}" if row["objective"] is not None else "-"
        head = f"N = {n:2d}: {res.status:16s} {row['time_s']:6.1f} s"
        tail = "  ".join(f"{k} {_share(v, row['objective'])}" for k, v in _others(row))
        print(f"{head}  objective {obj:>8}  gap {gap:>6}  {tail}", flush=True)
    return rows


def _others(row: dict) -> list[tuple[str, float | None]]:
    out = [("greedy", row["greedy"])] + ([("rollout", row["rollout"])] if "rollout" in row else [])
    return out + [(f"ddpg {Path(m).name}", v) for m, v in row.get("ddpg", {}).items()]


def _share(v: float | None, exact: float | None) -> str:
    if v is None:
        return "none"
    return f"{v:.1f}" + (f" ({v / exact:.1%})" if exact else "")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="17,20,21,22,24,26,28,30")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--rollout", action="store_true", help="also the rollout planner's steady state")
    ap.add_argument("--ddpg", nargs="*", default=[], help="trained actors' folders (each at its own N)")
    ap.add_argument("--months-scenario")
    ap.add_argument("--skip-months", action="store_true")
    ap.add_argument("--json")
    a = ap.parse_args()
    out: dict = {}
    print("== steady-state exact planner, default scenario, 2 Wh bins")
    sizes = [int(x) for x in a.sizes.split(",")]
    out["periodic"] = periodic_rows(sizes, a.time_limit, a.rollout, tuple(a.ddpg))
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
