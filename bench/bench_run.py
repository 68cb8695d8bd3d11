"""Benchmark: the default 17-UAV day end to end (``uav-twin run`` at --speed max), then its replay.

Prints wall time (target: under 60 s), MCAP size, messages logged, MAVLink messages received vs.
sent by the twin (losses), and the replay's wall time.  Run as a script::

    .venv/bin/python bench/bench_run.py [--plan PLAN] [--speed max] [--out DIR] [--keep]

Timings depend on the machine and on what else runs on it (shared CPUs: expect noise).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' support module

from support import BENCH_PORTS, free_base_port
from uav_twin.commands.run import default_plan_path
from uav_twin.missions.config import RunConfig, TwinConfig
from uav_twin.missions.executor import run_plan
from uav_twin.missions.plan import load_plan
from uav_twin.tools.replay import comparable, replay_log
from uav_twin.twin.emulator.clock import parse_speed


def one(plan, log, args, twin_process: bool) -> None:
    t0 = time.perf_counter()
    c0 = time.process_time()
    ch0 = os.times()
    res = run_plan(
        plan,
        log,
        RunConfig.headless(
            free_base_port(plan.n_uavs, ports=BENCH_PORTS),
            speed=parse_speed(args.speed),
            twin=TwinConfig(process=twin_process),
        ),
    )
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    ch1 = os.times()
    cpu_child = (ch1.children_user + ch1.children_system) - (ch0.children_user + ch0.children_system)
    run = res.summary["run"]
    size = log.stat().st_size
    print(
        f"run wall            {wall:8.2f} s   (target < 60 s; CPU s: executor process {cpu:.1f}, "
        f"twin child process {cpu_child:.1f})"
    )
    print(f"MCAP size           {size / 1e6:8.1f} MB  ({size / max(res.messages, 1):.1f} B/message)")
    print(f"messages logged     {res.messages:8d}     ({res.messages / wall:,.0f} /s wall)")
    print(
        f"MAVLink received    {run['mavlink_messages']:8d}     "
        f"(twin sent {run.get('twin_frames_sent', '?')}, "
        f"bad frames {run['bad_frames']})"
    )
    t = res.summary["totals"]
    print(
        f"schedule followed   {t['schedule_followed']}; battery within 1 %: {t['battery_within_1pct']}; "
        f"warnings {len(res.warnings)}; items missed/late {t['items_missed']}/{t['items_late']}"
    )
    if not args.no_replay:
        t1 = time.perf_counter()
        rep = replay_log(log)
        print(
            f"replay wall         {time.perf_counter() - t1:8.2f} s   "
            f"(summary equal to live: {comparable(rep.summary) == comparable(res.summary)})"
        )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plan", default=str(default_plan_path()))
    ap.add_argument("--speed", default="max")
    ap.add_argument("--out", help="folder for the log (default: a temporary folder)")
    ap.add_argument("--keep", action="store_true", help="keep the log")
    ap.add_argument("--no-replay", action="store_true")
    ap.add_argument(
        "--twin",
        choices=("process", "thread", "both"),
        default="process",
        help="embedded twin in its own process (default) or a thread of the executor; both: compare",
    )
    args = ap.parse_args()
    plan = load_plan(args.plan)
    tmp = None
    if args.out:
        out_dir = Path(args.out)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="bench_run_")
        out_dir = Path(tmp.name)
    log = out_dir / "bench_day.mcap"
    print(
        f"plan: {args.plan} ({plan.n_uavs} UAVs, {plan.n_hours} h); speed {args.speed}; cpus {os.cpu_count()}"
    )
    modes = ("process", "thread") if args.twin == "both" else (args.twin,)
    for mode in modes:
        print(f"--- twin in a {mode}")
        one(plan, log, args, mode == "process")
    if tmp is not None and not args.keep:
        tmp.cleanup()
    elif args.keep or args.out:
        print(f"log kept: {log}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
