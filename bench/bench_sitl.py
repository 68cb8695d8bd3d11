"""Benchmark: a busy window of the default plan flown on real SITL autopilots, beside the twin.

The UAVs of the bundled 17-UAV day that move most in the window (take-offs, repositions, the climb to
the charging level, landings) become a small plan (their schedule columns, P2 positions for that many
serving UAVs) flown with ``uav-twin run --hours A-B`` on ArduCopter SITL, on PX4 SITL and on the twin.
Per autopilot it prints: items reached of those due, each leg's flown time (from the previous item's
reach, or from the hour's start after a wait) against the plan's (distance / the scenario's speeds), by
kind of leg, and the energy shadow's battery at each hour's end against the plan's; wall time and the
achieved speed-up.  Run as a script::

    .venv/bin/python bench/bench_sitl.py [--hours 5-8] [--ardupilot 3] [--px4 2] [--skip px4] [--out DIR]

The SITL builds are found as ``uav-twin run --sitl`` finds them (``UAV_TWIN_SITL_DIR``; the workspace's
``shared/sitl`` when that is unset, through the tests' support module).  Wall times depend on the
machine and on what else runs on it.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' support module

from support import BENCH_PORTS, free_base_port, stock_tree
from uav_twin.commands.run import default_plan_path
from uav_twin.missions.config import RunConfig, SitlConfig
from uav_twin.missions.executor import run_plan
from uav_twin.missions.items import COMMAND_NAMES, HOME, WAIT
from uav_twin.missions.plan import Plan, load_plan, make_plan
from uav_twin.missions.window import parse_hours
from uav_twin.policies.planners import default_mapping
from uav_twin.twin.model import physics


def busy_plan(plan: Plan, first: int, last: int, n: int) -> tuple[Plan, list[int]]:
    """The ``n`` UAVs of ``plan`` whose level changes most in hours first..last-1, as their own plan."""
    S = plan.schedule_array()
    moves = [(int((S[first:last, i] != S[first - 1 : last - 1, i]).sum()), i) for i in range(plan.n_uavs)]
    cols = sorted(i for _m, i in sorted(moves, reverse=True)[:n])
    scen = plan.scenario.override(**{"fleet.n_uavs": n})
    mapping, _ = default_mapping(n)
    sub = make_plan(scen, mapping, S[:, cols], {"policy": "bench_sitl", "from_uavs": cols})
    return sub, cols


def legs(summary: dict, missions: list) -> dict[str, list[float]]:
    """Flown / planned time of every move, by kind (take-off, climb, descent, level, landing).  A move
    starts when the previous item was reached (after a wait: when its hour began)."""
    out: dict[str, list[float]] = {}
    for u, items in zip(summary["uavs"], missions, strict=True):
        reached = {k: r for k, _h, _e, r in u["timing"]}
        z = 0.0  # the UAV's altitude above home after its last move
        for k, it in enumerate(items):
            if it.kind == HOME or it.kind == WAIT:
                continue
            prev = items[k - 1] if k else None
            z_before, z = z, it.z
            if prev is None or k not in reached or (k - 1) not in reached:
                continue
            start = max(reached[k - 1], prev.expect_s) if prev.kind == WAIT else reached[k - 1]
            planned = it.expect_s - prev.expect_s
            if not planned > 1.0:
                continue
            kind = COMMAND_NAMES.get(it.command, str(it.command))
            if kind == "NAV_WAYPOINT":
                dz = it.z - z_before
                kind = "climb" if dz > 1 else "descent" if dz < -1 else "level"
            out.setdefault(kind, []).append((reached[k] - start) / planned)
    return out


def fly(
    label: str, plan: Plan, hours: str, tmp: Path, sitl: str | None = None, tree: Path | None = None
) -> None:
    """Fly ``hours`` of ``plan`` on ``sitl`` (from the build ``tree`` names, else the workspace's), or
    on the twin, and print its items, legs, batteries and speed."""
    first, end_s = parse_hours(hours, plan.n_hours)
    log = tmp / f"{label}.mcap"
    t0 = time.monotonic()
    base = free_base_port(plan.n_uavs, ports=BENCH_PORTS)
    sc = SitlConfig(autopilot=sitl, dir=None if tree is None else str(tree))
    cfg = RunConfig.headless(base, first_hour=first, end_s=end_s, sitl=sc)
    res = run_plan(plan, log, cfg)
    wall = time.monotonic() - t0
    s = res.summary
    run, tot = s["run"], s["totals"]
    missions = _missions(log)
    due = sum(u["items"] for u in s["uavs"])
    span = end_s - run["window"]["start_s"]
    print(f"\n== {label}: {plan.n_uavs} UAVs, hours {hours}")
    print(
        f"items reached       {sum(u['items_reached'] for u in s['uavs'])} / {due} "
        f"(missed {tot['items_missed']}, late {tot['items_late']}); "
        f"schedule followed {tot['schedule_followed']}"
    )
    for kind, r in sorted(legs(s, missions).items()):
        print(
            f"  {kind:<14} {len(r):3d} legs: flown / planned median {statistics.median(r):.3f}, "
            f"max {max(r):.3f}, within 5 %: {sum(abs(x - 1) <= 0.05 for x in r)}/{len(r)}"
        )
    dev = [
        abs(b - p)
        for h in s["hours"]
        if h["observed"] and first <= h["hour"]
        for b, p in zip(h["battery_wh"], h["battery_wh_predicted"], strict=True)
        if b is not None
    ]
    if dev:
        print(f"battery at hour ends  max |flown - plan| {max(dev):.2f} Wh over {len(dev)} UAV-hours")
    speedup = run.get("sitl_speedup")
    asked = f" (speed-up asked {speedup:g})" if speedup else ""
    print(f"wall {wall:.1f} s for {span:.0f} s simulated: {span / wall:.1f}x{asked}; messages {res.messages}")


def _missions(log: Path) -> list:
    import json

    from uav_twin.missions.items import item_from_dict
    from uav_twin.missions.mcaplog import LogReader

    r = LogReader(log)
    for _ in r.records():
        pass
    return [[item_from_dict(d) for d in m] for m in json.loads(r.metadata["run"]["missions"])]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", default="5-8")
    ap.add_argument("--ardupilot", type=int, default=3, help="ArduCopter vehicles (3)")
    ap.add_argument("--px4", type=int, default=2, help="PX4 vehicles (2)")
    ap.add_argument("--skip", action="append", default=[], choices=("twin", "ardupilot", "px4"))
    ap.add_argument("--out", help="keep the logs here")
    ap.add_argument(
        "--stock",
        action="store_true",
        help="start each autopilot from a stock tree (an ArduPilot / PX4-Autopilot checkout as their build "
        "tools leave it, made of links to the workspace's builds) instead of the wrapper folder",
    )
    args = ap.parse_args()
    full = load_plan(default_plan_path())
    first, end_s = parse_hours(args.hours, full.n_hours)
    tmp = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_sitl_"))
    tmp.mkdir(parents=True, exist_ok=True)
    last = int(np.ceil(end_s / physics.SECONDS_PER_HOUR))
    for who, n in (("ardupilot", args.ardupilot), ("px4", args.px4)):
        if who in args.skip or n <= 0:
            continue
        plan, cols = busy_plan(full, first, last, n)
        print(f"\n{who}: the default plan's UAVs {cols}")
        tree = stock_tree(tmp / "trees", who) if args.stock else None
        fly(who, plan, args.hours, tmp, sitl=who, tree=tree)
        if "twin" not in args.skip:
            fly(f"twin (same {n} UAVs)", plan, args.hours, tmp)
    print(f"\nlogs in {tmp}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
