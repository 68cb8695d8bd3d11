"""Benchmark: re-planning the rest of the day under faults, the actor against the exact planner.

Every row flies the bundled default plan (the paper's scenario, 17 UAVs) through ``uav-twin run
--speed max --hours A-B`` (the embedded twin) with one fault and ``--replan exact`` or ``--replan
actor`` (the shipped model that plans the paper's scenario), and prints what came of it: the flown
window's objective and served users against the plan's over the same hours, the hours that kept the
service floor, the re-plans made and the wall time of each re-planner call (from the summary's
``deviation.forecasts[].replan_s``; the executor's process is busy flying meanwhile).  Then, apart
from any flight, the time each re-planner takes to decide the rest of the day from the plan's own
state at a few hours (one UAV lost): the actor's decisions alone, the exact solve alone, and each
whole call (its candidates and their forecasts), the best of 3.  Faults:

* ``cloud``: a cloud layer, ``--cloud 11-15=0.3`` (30 % of the clear-sky harvest);
* ``lost``: a vehicle lost, ``--fault uav=U,at=HH:MM,motor=off`` (U: one serving at that hour);
* ``battery``: half a battery, ``--fault uav=U,at=HH:MM,battery=0.5``.

Usage::

    .venv/bin/python bench/bench_replan.py [--hours 10-18] [--only cloud lost battery]

The machine is shared: wall times are noisy; the re-planner times are each call's own.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))  # the tests' support module

from support import free_base_port, run_argv  # noqa: E402
from uav_twin.commands.run import default_plan_path  # noqa: E402
from uav_twin.missions.plan import load_plan  # noqa: E402
from uav_twin.twin.model import physics  # noqa: E402


def _serving_uav(hour: int) -> int:
    """A UAV the default plan has serving in ``hour``."""
    sched = load_plan(default_plan_path()).schedule_array()
    return int(next(i for i, lv in enumerate(sched[hour]) if lv == physics.SERVE))


def faults(first: int) -> dict[str, list[str]]:
    h = first + 1
    u = _serving_uav(h)
    return {
        "cloud": ["--cloud", f"{first + 1}-{first + 5}=0.3"],
        "lost": ["--fault", f"uav={u},at={h:02d}:30,motor=off"],
        "battery": ["--fault", f"uav={u},at={h:02d}:30,battery=0.5"],
    }


def fly(tmp: Path, name: str, hours: str, flags: list[str]) -> dict:
    d = tmp / name
    d.mkdir(parents=True)
    argv = run_argv(default_plan_path(), d / "day.mcap", "--speed", "max", "--hours", hours, "--no-progress")
    argv += ["--base-port", str(free_base_port(17)), "--quiet", *flags]
    t0 = time.perf_counter()
    r = subprocess.run(argv, capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t0
    if r.returncode not in (0, 1, 3):
        return {"rc": r.returncode, "wall_s": wall, "note": r.stderr.strip()[-200:]}
    s = json.loads((d / "summary.json").read_text())
    dev = s.get("deviation", {})
    calls = [f["replan_s"] for f in dev.get("forecasts", []) if "replan_s" in f]
    tot = s["totals"]
    return {
        "rc": r.returncode,
        "wall_s": wall,
        "objective": tot.get("objective"),
        "planned": tot.get("objective_predicted"),
        "served": tot.get("served_users"),
        "floor_ok": f"{tot.get('service_ok_hours')}/{tot.get('hours_observed')}",
        "replans": len(dev.get("replans", [])),
        "calls": calls,
    }


def decide_times(hours: tuple[int, ...] = (10, 14, 18)) -> list[dict]:
    """Wall ms to decide the rest of the day from the plan's state at each of ``hours`` (battery 90 %
    of the plan's, one serving UAV lost): the actor alone, exact alone, each whole re-planner call."""
    import numpy as np

    from uav_twin.policies.common.problem import problem_from_tables
    from uav_twin.policies.replan import ActorReplanner, _exact_tail, replan_rest_of_day, shipped_model

    plan = load_plan(default_plan_path())
    prob = problem_from_tables(plan.scenario, plan.served_users, plan.total_users)
    actor = ActorReplanner(prob, shipped_model(prob))
    s, served, total = plan.scenario, np.asarray(plan.served_users), np.asarray(plan.total_users)
    sched = plan.schedule_array()
    ev = prob.evaluate(sched)
    cap = np.full(prob.n_uavs, s.battery.capacity_wh)
    rows = []
    for h in hours:
        e, lv = ev.battery_end_wh[h - 1] * 0.9, sched[h - 1]
        dead = np.zeros(prob.n_uavs, bool)
        dead[_serving_uav(h)] = True
        state = (h, e, lv)
        jobs = {
            "actor decisions": partial(actor.actor_tail, *state, dead),
            "exact solve": partial(_exact_tail, s, served, total, *state, dead),
            "--replan actor call": partial(actor, s, served, total, *state, cap, dead),
            "--replan exact call": partial(replan_rest_of_day, s, served, total, *state, cap, dead),
        }
        row = {"hour": h}
        for name, job in jobs.items():
            best = float("inf")
            for _ in range(3):
                t0 = time.perf_counter()
                job()
                best = min(best, time.perf_counter() - t0)
            row[name] = 1e3 * best
        rows.append(row)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", default="10-18", help="the window flown (default 10-18)")
    ap.add_argument("--only", nargs="*", default=None, help="faults to run (default: all)")
    args = ap.parse_args()
    first = int(args.hours.split("-")[0])
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-replan-") as t:
        tmp = Path(t)
        for fault, flags in faults(first).items():
            if args.only and fault not in args.only:
                continue
            for kind in ("exact", "actor"):
                print(f"... {fault} --replan {kind}", file=sys.stderr, flush=True)
                row = fly(tmp, f"{fault}-{kind}", args.hours, [*flags, "--replan", kind])
                rows.append({"fault": fault, "replanner": kind, "flags": " ".join(flags), **row})
    print(f"\nbundled default plan (17 UAVs, the paper's scenario), hours {args.hours}, --speed max")
    hdr = (
        f"{'fault':<8} {'replan':<6} {'rc':>3} {'objective':>10} {'planned':>9} {'served':>8} "
        f"{'floor ok':>8} {'replans':>7} {'calls':>5} {'call ms (max)':>13} {'wall s':>7}  flags"
    )
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        calls = r.get("calls") or []
        ms = f"{1e3 * max(calls):.1f}" if calls else "-"

        def num(k: str, r: dict = r) -> str:
            v = r.get(k)
            return "-" if v is None else f"{v:.1f}"

        print(
            f"{r['fault']:<8} {r['replanner']:<6} {r['rc']:>3} {num('objective'):>10} {num('planned'):>9} "
            f"{num('served'):>8} {r.get('floor_ok', '-'):>8} {r.get('replans', '-')!s:>7} {len(calls):>5} "
            f"{ms:>13} {r['wall_s']:>7.1f}  {r['flags']} {r.get('note', '')}"
        )
    print("\ndeciding the rest of the day from the plan's state (batteries 90 %, one serving UAV lost),")
    print("wall ms, best of 3:")
    rows = decide_times()
    names = [k for k in rows[0] if k != "hour"]
    print(f"{'from hour':>9} " + " ".join(f"{n:>20}" for n in names))
    for r in rows:
        print(f"{r['hour']:>9} " + " ".join(f"{r[n]:>20.1f}" for n in names))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
