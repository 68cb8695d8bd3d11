"""``uav-twin run``: fly a plan's day on the twin (or on vehicles given with --connect), log it to MCAP."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from importlib import resources
from pathlib import Path

from uav_twin.commands.common import add_fault_args, add_quiet, link_faults
from uav_twin.commands.sitl import add_bringup_wall, add_sitl_build_args, check_bringup_wall


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="fly a plan's day on the twin (or --connect vehicles), log it to MCAP, print the summary",
        description="Upload every UAV's mission, start it, watch the day against the plan's prediction, "
        "log every MAVLink message to MCAP (for Foxglove) and write summary.json beside the log. "
        "SIGINT/SIGTERM end the day cleanly (see --on-stop); exit 0 flown as planned, 1 not, 2 bad input, "
        "3 a link or vehicle failed (left on the ground while the rest flew, or none could fly), 130/143 "
        "stopped by SIGINT/SIGTERM.",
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
        "--protocol-timeout",
        type=float,
        default=1.5,
        metavar="S",
        help="wall seconds per mission/command protocol step before a retry, at most (1.5, the protocol's "
        "default; mission and parameter steps wait less once the link's round trip is measured)",
    )
    p.add_argument(
        "--upload-deadline",
        type=float,
        metavar="S",
        help="wall seconds per vehicle for its mission upload, whole restarts included, before it is left on "
        "the ground (default: from its mission's size and the link's measured loss and round trip, >= 30)",
    )
    p.add_argument(
        "--on-stop",
        choices=("land", "hold"),
        default="land",
        help="on SIGINT/SIGTERM every UAV lands or holds",
    )
    p.add_argument("--signing-key", metavar="FILE", help="sign everything sent (MAVLink 2 signing, key file)")
    g = p.add_argument_group(
        "faults of the embedded twin (not with --connect: give them to `uav-twin twin` there)"
    )
    add_fault_args(g)
    g.add_argument(
        "--unplug",
        action="append",
        default=[],
        metavar="UAV@HH:MM=S",
        help="vehicle UAV's link silent for S wall seconds from simulated HH:MM, e.g. 1@01:30=30; repeatable",
    )
    p.add_argument(
        "--replan",
        action="store_true",
        help="when the measured state breaks the rest of the plan, re-plan the remaining hours from it "
        "and upload the changed missions (without: report which constraint breaks and when)",
    )
    g = p.add_argument_group("real autopilots (SITL)")
    g.add_argument(
        "--sitl",
        choices=("ardupilot", "px4"),
        help="fly on one SITL vehicle per UAV (ArduCopter or PX4 SIH) instead of the twin, each at its home",
    )
    add_sitl_build_args(g)
    g.add_argument(
        "--sitl-speed",
        type=float,
        metavar="X",
        help="SITL speed-up (default: what 2 cores sustain for the fleet; ArduCopter up to 50, PX4 up to 10)",
    )
    add_bringup_wall(g)
    p.add_argument(
        "--twin-autopilot",
        choices=("px4", "ardupilot"),
        default="px4",
        help="the autopilot the embedded twin claims and behaves as (default px4)",
    )
    p.add_argument(
        "--twin-timing",
        choices=("ideal", "autopilot"),
        default="ideal",
        help="how long the embedded twin's moves take: ideal (distance / speed, the plan's; default) or "
        "autopilot (plus the spin-up, settling and landing start measured on that autopilot's SITL build)",
    )
    p.add_argument(
        "--twin-shards",
        type=int,
        default=1,
        metavar="K",
        help="run the embedded twin as K processes, each flying a share of the fleet on its own core "
        "(default 1: one process beside the executor's)",
    )
    p.add_argument(
        "--hours",
        metavar="A-B",
        help="fly the window from A:00 (from the plan's state then) to B (H or H:MM), e.g. 5-8 or 5-5:20",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_quiet(p)
    p.set_defaults(func=run)


def default_plan_path() -> Path:
    return Path(str(resources.files("uav_twin").joinpath("data/default_plan.json")))


def run(args: argparse.Namespace) -> int:
    from uav_twin.missions.executor import RunOptions, run_plan
    from uav_twin.missions.plan import load_plan
    from uav_twin.missions.window import parse_hours
    from uav_twin.policies.replan import replan_rest_of_day
    from uav_twin.twin.emulator.clock import parse_speed
    from uav_twin.twin.model.errors import UavTwinError

    speed = parse_speed(args.speed)
    if not 1 <= args.base_port <= 65535 - 300:
        raise UavTwinError(f"--base-port: expected a UDP port 1..65235, got {args.base_port}")
    if not 1 <= args.twin_shards <= 16:
        raise UavTwinError(f"--twin-shards: expected 1 to 16 processes, got {args.twin_shards}")
    if not 0.05 <= args.protocol_timeout <= 60:
        raise UavTwinError(f"--protocol-timeout: expected 0.05..60 s, got {args.protocol_timeout}")
    if args.upload_deadline is not None and not args.upload_deadline > 0:
        raise UavTwinError(
            f"--upload-deadline: expected a positive number of seconds, got {args.upload_deadline}"
        )
    if args.timeout <= 0:
        raise UavTwinError(f"--timeout: expected a positive number of seconds, got {args.timeout}")
    key = None
    if args.signing_key:
        from uav_twin.twin.emulator.signing import load_key

        key = load_key(args.signing_key)
    plan_path = Path(args.plan) if args.plan else default_plan_path()
    plan = load_plan(plan_path)
    faults = _fault_options(args, plan)
    out = Path(args.out) if args.out else Path("runs") / f"{plan_path.stem}.mcap"
    if out.suffix.lower() != ".mcap":
        raise UavTwinError(f"--out {out}: expected a .mcap file name")
    first_hour, end_s = parse_hours(args.hours, plan.n_hours) if args.hours else (0, None)
    check_bringup_wall(args.bringup_wall)
    if args.sitl_speed is not None and not 0 < args.sitl_speed <= 1000:
        raise UavTwinError(f"--sitl-speed: expected a speed-up in (0, 1000], got {args.sitl_speed:g}")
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
            protocol_timeout_s=args.protocol_timeout,
            upload_deadline_s=args.upload_deadline,
            replanner=replan_rest_of_day if args.replan else None,
            sitl=args.sitl,
            twin_autopilot=args.twin_autopilot,
            twin_timing=args.twin_timing,
            twin_shards=args.twin_shards,
            sitl_dir=args.sitl_dir,
            sitl_bin=args.sitl_bin,
            sitl_params=args.sitl_params,
            sitl_speed=args.sitl_speed,
            bringup_wall_s=args.bringup_wall,
            first_hour=first_hour,
            end_s=end_s,
            **faults,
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
    if res.summary["run"].get("vehicle_failures"):
        return 3  # a link or vehicle failed: it was left on the ground, the rest flew
    # 0: the day was flown as planned (battery deviations are reported, not failures); 1: it was not
    return 0 if t["schedule_followed"] and t["items_missed"] == 0 else 1


def _fault_options(args: argparse.Namespace, plan) -> dict:
    """The fault flags as RunOptions fields (one-line UavTwinError on bad input)."""
    from uav_twin.twin.emulator.faults import VehicleFault, apply_clouds, parse_index_list, parse_time_of_day
    from uav_twin.twin.model.errors import UavTwinError

    lf = link_faults(args)
    faulty = parse_index_list(args.faulty_uavs, "--faulty-uavs") if args.faulty_uavs else None
    faults = [VehicleFault.parse(spec) for spec in args.fault]
    unplugs = []
    for spec in args.unplug:
        who, at_sep, rest = spec.partition("@")
        when, eq, secs = rest.partition("=")
        try:
            uav, wall_s = int(who), float(secs)
        except ValueError:
            raise UavTwinError(f"--unplug {spec!r}: expected UAV@HH:MM=SECONDS, e.g. 1@01:30=30") from None
        if not at_sep or not eq or not 0 < wall_s <= 3600 or uav < 0:
            raise UavTwinError(f"--unplug {spec!r}: expected UAV@HH:MM=SECONDS (0 < SECONDS <= 3600)")
        unplugs.append((uav, parse_time_of_day(when), wall_s))
    n = plan.n_uavs
    for what, idx in (
        ("--faulty-uavs", faulty or set()),
        ("--fault", {f.uav for f in faults}),
        ("--unplug", {u[0] for u in unplugs}),
    ):
        bad = sorted(i for i in idx if not 0 <= i < n)
        if bad:
            raise UavTwinError(f"{what}: vehicle index {bad[0]} out of range 0..{n - 1} (0-based)")
    twin_scenario = None
    if args.cloud:
        sc = plan.scenario
        cf = apply_clouds(tuple(sc.solar.cloud_factor), plan.n_hours, args.cloud)
        twin_scenario = sc.override(**{"solar.cloud_factor": cf})
    if args.connect and (lf.active or faults or unplugs or args.cloud):
        raise UavTwinError(
            "--loss/--delay/--fault/--unplug/--cloud act on the embedded twin: without --connect "
            "(or start `uav-twin twin` with them and --connect to it)"
        )
    return {
        "link_faults": lf if lf.active else None,
        "faulty_uavs": faulty,
        "fault_seed": args.fault_seed,
        "faults": faults,
        "twin_scenario": twin_scenario,
        "unplugs": unplugs,
    }
