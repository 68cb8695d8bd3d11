"""``uav-twin twin``: run N emulated MAVLink 2 UAVs (the digital twin) until Ctrl-C / SIGTERM."""

from __future__ import annotations

import argparse
import signal
import sys
import threading


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "twin",
        help="run N emulated MAVLink 2 UAVs with the paper's physics in fast simulated time",
        description=(
            "Vehicle i (sysid i+1, compid 1) sends to 127.0.0.1:BASE_PORT+i (connect with MAVSDK "
            "udpin://0.0.0.0:PORT or pymavlink udpin:127.0.0.1:PORT) and answers whoever writes to it."
        ),
    )
    p.add_argument(
        "--uavs", type=int, metavar="N", help="number of vehicles (default: the scenario's fleet.n_uavs)"
    )
    p.add_argument(
        "--base-port", type=int, default=14540, metavar="P", help="client port of vehicle 1 (default 14540)"
    )
    p.add_argument(
        "--vehicle-port-base",
        type=int,
        metavar="P",
        help="vehicle i binds P+i (default BASE_PORT+1000; 0 = any free port)",
    )
    p.add_argument(
        "--speed",
        default="720",
        metavar="X|max",
        help="simulated seconds per wall second, or 'max' (default 720: the day in 2 minutes)",
    )
    p.add_argument("--scenario", metavar="FILE", help="TOML or JSON scenario (default: built-in)")
    p.add_argument(
        "--bind", default="127.0.0.1", metavar="ADDR", help="address the vehicles bind (default 127.0.0.1)"
    )
    p.add_argument(
        "--start-paused",
        action="store_true",
        help="hold the clock at 00:00 until the first MISSION_START / AUTO.MISSION on any vehicle",
    )
    p.add_argument(
        "--exit-at-day-end", action="store_true", help="exit 0 once the simulated day (n_hours) is over"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from twin.clock import parse_speed
    from twin.fleet import FleetEmulator
    from twin.scenario import load_scenario

    speed = parse_speed(args.speed)
    scenario = load_scenario(args.scenario)
    fleet = FleetEmulator(
        scenario,
        n_uavs=args.uavs,
        base_port=args.base_port,
        speed=speed,
        bind=args.bind,
        start_paused=args.start_paused,
        vehicle_port_base=args.vehicle_port_base,
    )
    stop = threading.Event()

    def _on_signal(signum: int, _frame: object) -> None:
        stop.set()

    old = signal.signal(signal.SIGTERM, _on_signal)
    fleet.start()
    try:
        day_s = scenario.fleet.n_hours * 3600.0
        pace = (
            "as fast as possible"
            if speed is None
            else f"{speed:g}x (the {day_s / 3600:g} h day in {day_s / speed:.0f} s)"
        )
        print(
            f"uav-twin twin: {fleet.n_uavs} UAVs, speed {pace}, day {scenario.site.date}"
            f"{', clock paused until MISSION_START' if args.start_paused else ''}",
            flush=True,
        )
        for line in fleet.describe():
            print(line, flush=True)
        print("ready (Ctrl-C or SIGTERM to stop)", flush=True)
        while not stop.is_set():
            if not fleet.running:
                print("uav-twin twin: the fleet loop stopped unexpectedly", file=sys.stderr)
                return 1
            if args.exit_at_day_end and fleet.clock.now() >= day_s:
                break
            stop.wait(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        fleet.stop()
        signal.signal(signal.SIGTERM, old)
    st = fleet.stats()
    print(
        f"stopped at sim {st['sim_s'] / 3600:.2f} h: {st['frames_sent']:.0f} MAVLink frames sent, "
        f"worst heartbeat gap {st['heartbeat_max_gap_s']:.2f} s",
        flush=True,
    )
    return 0
