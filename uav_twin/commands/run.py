"""``uav-twin run``: fly a plan's day on the twin (or on vehicles given with --connect), log it to MCAP."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from importlib import resources
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="fly a plan's day on the twin (or --connect vehicles), log it to MCAP, print the summary",
        description="Upload every UAV's mission, start it, watch the day against the plan's prediction, "
        "log every MAVLink message to MCAP (for Foxglove) and write summary.json beside the log. "
        "SIGINT/SIGTERM end the day cleanly (see --on-stop); exit 0 flown as planned, 1 not, 2 bad input, "
        "130/143 stopped by SIGINT/SIGTERM.",
    )
    p.add_argument("--plan", metavar="PLAN.json", help="plan file (default: the bundled default plan)")
    p.add_argument(
        "--out", metavar="LOG.mcap", default=None, help="MCAP log to write (default: runs/<plan>.mcap)"
    )
    p.add_argument("--speed", default="720", help="simulated seconds per wall second, or 'max' (default 720)")
    p.add_argument(
        "--connect",
        nargs="+",
        metavar="URL",
        help="attach to running vehicles instead of the embedded twin, one UDP listen URL per UAV "
        "(udpin://0.0.0.0:14540 ...)",
    )
    p.add_argument(
        "--attach",
        action="store_true",
        help="the vehicles already fly this plan (e.g. after a killed run): rebuild their state from them, "
        "re-upload only missions they do not hold, continue logging into --out",
    )
    p.add_argument(
        "--base-port", type=int, default=14540, help="embedded twin: vehicle i talks to base+i (14540)"
    )
    p.add_argument(
        "--timeout", type=float, default=15.0, help="seconds to wait for a vehicle's first HEARTBEAT"
    )
    p.add_argument(
        "--on-stop",
        choices=("land", "hold"),
        default="land",
        help="on SIGINT/SIGTERM every UAV lands or holds",
    )
    p.add_argument("--signing-key", metavar="FILE", help="sign everything sent (MAVLink 2 signing, key file)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def default_plan_path() -> Path:
    return Path(str(resources.files("uav_twin").joinpath("data/default_plan.json")))


def run(args: argparse.Namespace) -> int:
    from missions.executor import RunOptions, run_plan
    from missions.plan import load_plan
    from twin.clock import parse_speed
    from twin.errors import UavTwinError

    speed = parse_speed(args.speed)
    if not 1 <= args.base_port <= 65535 - 300:
        raise UavTwinError(f"--base-port: expected a UDP port 1..65235, got {args.base_port}")
    if args.timeout <= 0:
        raise UavTwinError(f"--timeout: expected a positive number of seconds, got {args.timeout}")
    key = None
    if args.signing_key:
        from twin.signing import load_key

        key = load_key(args.signing_key)
    plan_path = Path(args.plan) if args.plan else default_plan_path()
    plan = load_plan(plan_path)
    out = Path(args.out) if args.out else Path("runs") / f"{plan_path.stem}.mcap"
    if out.suffix.lower() != ".mcap":
        raise UavTwinError(f"--out {out}: expected a .mcap file name")
    stop = threading.Event()
    stop.reason = ""  # type: ignore[attr-defined]

    def on_signal(signum: int, _frame: object) -> None:
        if stop.is_set():  # a second signal: abort now
            raise KeyboardInterrupt
        stop.reason = signal.Signals(signum).name  # type: ignore[attr-defined]
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        opts = RunOptions(
            speed=speed,
            base_port=args.base_port,
            connect=args.connect,
            attach=args.attach,
            answer_timeout_s=args.timeout,
            progress=not args.no_progress,
            quiet=args.quiet,
            on_stop=args.on_stop,
            stop_event=stop,
            signing_key=key,
        )
        res = run_plan(plan, out, opts)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    t = res.summary["totals"]
    if not opts.quiet and res.warnings:
        print(f"uav-twin run: {len(res.warnings)} warning(s), all in the log's /events", file=sys.stderr)
    if stop.is_set():
        return 128 + int(getattr(signal, stop.reason, signal.SIGINT))  # type: ignore[attr-defined]
    # 0: the day was flown as planned (battery deviations are reported, not failures); 1: it was not
    return 0 if t["schedule_followed"] and t["items_missed"] == 0 else 1
