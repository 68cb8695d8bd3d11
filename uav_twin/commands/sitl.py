"""``uav-twin sitl``: start one real SITL autopilot per UAV of a plan, each at its home, until Ctrl-C."""

from __future__ import annotations

import argparse
import signal
import sys
import threading


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sitl",
        help="start one SITL autopilot (ArduCopter or PX4 SIH) per UAV of a plan, for uav-twin run --connect",
        description="Start one SITL vehicle per UAV of the plan at that UAV's home, with distinct system ids "
        "and ports, and print the --connect URLs for `uav-twin run` (ArduCopter's clock starts at the "
        "window's start on the plan's day).  Runs until Ctrl-C or SIGTERM, then stops every vehicle.",
    )
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), required=True, help="which autopilot")
    p.add_argument("--plan", metavar="PLAN.json", help="plan file (default: the bundled default plan)")
    p.add_argument(
        "--hours", metavar="A-B", help="the window `uav-twin run --hours A-B` will fly (sets the clock)"
    )
    add_sitl_build_args(p)
    p.add_argument(
        "--sitl-speed",
        type=float,
        metavar="X",
        help="speed-up (default: what the cores free at the start sustain, measured)",
    )
    p.add_argument("--base-port", type=int, default=14540, metavar="P", help="first listen port (14540)")
    add_sitl_nice(p)
    add_bringup_wall(p)
    p.set_defaults(func=run)


def add_sitl_build_args(p: argparse.ArgumentParser) -> None:
    """``--sitl-dir DIR`` | ``--sitl-bin FILE [--sitl-params FILE]``: where the SITL autopilot is."""
    p.add_argument(
        "--sitl-dir",
        metavar="DIR",
        help="the autopilot's build: an ArduPilot checkout after ./waf copter (build/sitl/bin/arducopter, "
        "Tools/autotest/default_params/copter.parm), a PX4-Autopilot checkout after make px4_sitl "
        "(build/px4_sitl_default/bin/px4 and etc/), or a folder with arducopter/run.sh and px4/run.sh "
        "(default: $UAV_TWIN_SITL_DIR, folders separated by ':')",
    )
    p.add_argument(
        "--sitl-bin", metavar="FILE", help="a bare arducopter or px4 SITL binary instead of --sitl-dir"
    )
    p.add_argument(
        "--sitl-params",
        metavar="FILE",
        help="with --sitl-bin (ArduPilot): its defaults, Tools/autotest/default_params/copter.parm "
        "(default: found from the binary's place in its checkout)",
    )


def add_sitl_nice(p: argparse.ArgumentParser) -> None:
    """``--sitl-nice N``: the autopilots' niceness."""
    from uav_twin.missions.config import SitlConfig

    default = SitlConfig.nice
    p.add_argument(
        "--sitl-nice",
        type=int,
        default=default,
        metavar="N",
        help=f"the SITL autopilots' niceness, -20..19 (default {default}; negative, e.g. -19, runs them "
        "ahead of the host's other work where the host allows it, e.g. as root: a starved PX4 SIH runs "
        "its controllers late on its own clock)",
    )


def add_bringup_wall(p: argparse.ArgumentParser) -> None:
    """``--bringup-wall S``: the wall time a window's lead allows for the bring-up."""
    from uav_twin.missions.config import SitlConfig

    default = SitlConfig.bringup_wall_s
    p.add_argument(
        "--bringup-wall",
        type=float,
        default=default,
        metavar="S",
        help=f"with --hours: wall s the bring-up, upload and start may take before the window's first "
        f"moves (default {default:g}; more through a lossy or slow link: e.g. 60 at 20 %% loss)",
    )


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from uav_twin.commands.run import default_plan_path
    from uav_twin.missions.config import SitlConfig
    from uav_twin.missions.plan import load_plan
    from uav_twin.missions.sitl import sitl_fleet
    from uav_twin.missions.window import parse_hours, sitl_speed, window_start_s

    plan = load_plan(Path(args.plan) if args.plan else default_plan_path())
    first_hour, _ = parse_hours(args.hours, plan.n_hours) if args.hours else (0, None)
    sc = SitlConfig(
        args.autopilot,
        args.sitl_dir,
        bin=args.sitl_bin,
        params=args.sitl_params,
        speed=args.sitl_speed,
        nice=args.sitl_nice,
        bringup_wall_s=args.bringup_wall,
    )
    speed = sc.speed or sitl_speed(sc.autopilot, plan.n_uavs)  # measured once: the lead and the fleet
    start_s = window_start_s(plan, first_hour, sc.autopilot, speed, sc.bringup_wall_s)
    fleet = sitl_fleet(
        plan,
        sc.autopilot,
        sc.dir,
        speed,
        start_s,
        args.base_port,
        sitl_bin=sc.bin,
        sitl_params=sc.params,
        nice=sc.nice,
    )
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with fleet:
            for v in fleet.vehicles:
                print(f"uav{v.index}: {args.autopilot} sysid {v.sysid}, connect udpin://127.0.0.1:{v.port}")
            urls = " ".join(f"udpin://127.0.0.1:{v.port}" for v in fleet.vehicles)
            print(f"uav-twin run --connect {urls}", flush=True)
            while not stop.wait(0.5):
                dead = fleet.dead()
                if dead:
                    print(f"uav-twin sitl: {dead[0]}", file=sys.stderr)
                    return 1
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 0
