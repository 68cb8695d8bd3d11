"""Multi-day benchmark: a K-day steady-state plan at the perpetual fleet size, flown on end in the twin.

    .venv/bin/python bench/bench_multiday.py [--days 7] [--uavs N] [--json FILE]

(1) the perpetual fleet size of the default scenario (``uav-twin size``; ``--uavs`` skips it);
(2) ``uav-twin plan --days K --periodic`` at that size: wall time, the objective per day;
(3) ``uav-twin run --speed max`` of that plan (one run, one MCAP): wall time, the log's size, the
    batteries at each midnight against the plan (the largest difference over the UAVs), violations,
    and ``uav-twin replay`` of the log giving the same per-day summary.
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

import numpy as np

from uav_twin.missions.plan import load_plan
from uav_twin.policies.planners import default_mapping
from uav_twin.policies.sizing import size_fleet
from uav_twin.twin.model.scenario import load_scenario


def _cli(*args: str) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "uav_twin", *args], capture_output=True, text=True)
    if r.returncode not in (0, 1):
        raise SystemExit(f"uav-twin {args[0]} failed: {r.stderr.strip()[-500:]}")
    return r, time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=int, default=7)
    ap.add_argument("--uavs", type=int, help="fleet size (default: the perpetual size from 'uav-twin size')")
    ap.add_argument("--json")
    a = ap.parse_args()
    out: dict = {"days": a.days}
    n = a.uavs
    if n is None:
        t0 = time.perf_counter()
        n = size_fleet(load_scenario(None), default_mapping(17)[0]).perpetual
        print(f"perpetual fleet: N = {n} ({time.perf_counter() - t0:.1f} s)", flush=True)
    out["n_uavs"] = n
    with tempfile.TemporaryDirectory() as tmp:
        plan_path, log = Path(tmp) / "week.json", Path(tmp) / "run" / "week.mcap"
        flags = ("--days", str(a.days), "--periodic", "--uavs", str(n))
        _, plan_s = _cli("plan", *flags, "--out", str(plan_path))
        plan = load_plan(plan_path)
        print(f"plan --days {a.days} --periodic: {plan_s:.1f} s, objective {plan.predicted['objective']:.1f}")
        r, run_s = _cli("run", "--plan", str(plan_path), "--speed", "max", "--out", str(log), "--no-progress")
        live = json.loads((log.parent / "summary.json").read_text())
        _, rep_s = _cli("replay", str(log), "--out", str(Path(tmp) / "rep"), "--no-plots", "--quiet")
        again = json.loads((Path(tmp) / "rep" / "summary.json").read_text())
        pred = plan.evaluate().battery_end_wh
        rows = []
        for d in live["days"]:
            want = pred[24 * d["day"] + 23]
            got = np.array([np.nan if v is None else v for v in d["battery_wh"]])
            rows.append(
                {
                    "day": d["day"],
                    "date": d["date"],
                    "objective": d["objective"],
                    "objective_predicted": d["objective_predicted"],
                    "midnight_wh": [round(float(v), 1) for v in got],
                    "midnight_max_dev_wh": round(float(np.nanmax(np.abs(got - want))), 3),
                    "service_ok_hours": d["service_ok_hours"],
                    "sustainable_hours": d["sustainable_hours"],
                }
            )
        tot = live["totals"]
        out.update(
            plan_s=round(plan_s, 1),
            run_wall_s=round(run_s, 1),
            replay_s=round(rep_s, 1),
            log_mb=round(log.stat().st_size / 1e6, 1),
            exit_status=r.returncode,
            violations=2 * tot["hours"] - tot["service_ok_hours"] - tot["sustainable_hours"],
            items_missed=tot["items_missed"],
            replay_equal=again["days"] == live["days"] and again["totals"] == tot,
            per_day=rows,
        )
    print(f"run --speed max: {out['run_wall_s']} s wall for {a.days} days x {n} UAVs, log {out['log_mb']} MB")
    print("day  date        objective (plan)    midnight Wh    max |dev| Wh  service/sustainable")
    for row in rows:
        mw = row["midnight_wh"]
        print(
            f"{row['day']:>3}  {row['date']}  {row['objective']:>8.1f} ({row['objective_predicted']:>8.1f})"
            f"  {min(mw):>5.0f}-{max(mw):<5.0f}  {row['midnight_max_dev_wh']:>10.3f}"
            f"    {row['service_ok_hours']}/{row['sustainable_hours']}"
        )
    print(
        f"violations {out['violations']}, items missed {out['items_missed']}, exit {out['exit_status']}, "
        f"replay equals live: {out['replay_equal']} ({out['replay_s']} s)"
    )
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
