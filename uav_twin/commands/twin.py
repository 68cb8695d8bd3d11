"""``uav-twin twin``: run N emulated MAVLink 2 UAVs (the digital twin) until Ctrl-C / SIGTERM."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from uav_twin.commands import common


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "twin",
        help="run N emulated MAVLink 2 UAVs with the paper's physics, at real time or faster",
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
        default="1",
        metavar="X|max",
        help="simulated seconds per wall second, or 'max' (default 1: real time, as a person at a ground "
        "station meets a vehicle; e.g. 60 or 720 for a faster day)",
    )
    p.add_argument("--scenario", metavar="FILE", help="TOML or JSON scenario (default: built-in)")
    p.add_argument(
        "--autopilot",
        default="px4",
        choices=("px4", "ardupilot"),
        help="which autopilot the vehicles behave as: identity, modes, mission protocol, parameters "
        "(default px4; see docs/autopilots.md)",
    )
    p.add_argument(
        "--timing",
        default="ideal",
        choices=("ideal", "autopilot"),
        help="how long moves take: ideal (distance / speed, the paper's model; default) or autopilot "
        "(plus the spin-up, settling and landing start measured on that autopilot's SITL build)",
    )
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
    g = p.add_argument_group("link faults (both directions of each impaired link; wall-clock times)")
    common.add_fault_args(g)
    g = p.add_argument_group("security")
    g.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing key file (64 hex chars or a passphrase): vehicles sign what they send "
        "and reject unsigned or wrongly signed commands and mission uploads",
    )
    g.add_argument(
        "--unsigned-uavs",
        metavar="I,J",
        help="0-based vehicle indices whose links stay unsigned (MAVSDK 4.1 cannot sign)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from uav_twin.twin.emulator.clock import parse_speed
    from uav_twin.twin.emulator.faults import VehicleFault, apply_clouds, parse_index_list
    from uav_twin.twin.emulator.fleet import FleetEmulator
    from uav_twin.twin.emulator.netem import LinkFaults
    from uav_twin.twin.emulator.signing import load_key
    from uav_twin.twin.model.errors import UavTwinError
    from uav_twin.twin.model.scenario import load_scenario

    speed = parse_speed(args.speed)
    scenario = load_scenario(args.scenario)
    if args.cloud:
        cf = apply_clouds(scenario.solar.cloud_factor, scenario.fleet.n_hours, args.cloud)
        scenario = scenario.override(**{"solar.cloud_factor": cf})
    lf = common.link_faults(args)
    link_faults: LinkFaults | dict[int, LinkFaults] | None = lf if lf.active else None
    if args.faulty_uavs is not None:
        if not lf.active:
            raise UavTwinError("--faulty-uavs: give a link fault too (--loss, --delay, ...)")
        link_faults = dict.fromkeys(parse_index_list(args.faulty_uavs, "--faulty-uavs"), lf)
    key = load_key(args.signing_key) if args.signing_key else None
    unsigned = parse_index_list(args.unsigned_uavs, "--unsigned-uavs") if args.unsigned_uavs else set()
    if unsigned and key is None:
        raise UavTwinError("--unsigned-uavs: only meaningful with --signing-key FILE")
    fleet = FleetEmulator(
        scenario,
        n_uavs=args.uavs,
        base_port=args.base_port,
        speed=speed,
        bind=args.bind,
        start_paused=args.start_paused,
        vehicle_port_base=args.vehicle_port_base,
        link_faults=link_faults,
        fault_seed=args.fault_seed,
        faults=[VehicleFault.parse(f) for f in args.fault],
        signing_key=key,
        unsigned_uavs=unsigned,
        autopilot=args.autopilot,
        timing=args.timing,
    )
    stop = threading.Event()

    def _on_signal(signum: int, _frame: object) -> None:
        stop.set()

    old = signal.signal(signal.SIGTERM, _on_signal)
    fleet.start()
    try:
        day_s = scenario.fleet.n_hours * 3600.0
        print(_banner(args, fleet.n_uavs, scenario, speed), flush=True)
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
        f"worst heartbeat gap {st['heartbeat_max_gap_s']:.2f} s; received {st['rx_messages']:.0f}, "
        f"dropped {st['rx_bad']:.0f} bad, {st['rx_wrong_target']:.0f} for other targets, "
        f"{st['rx_rejected']:.0f} rejected (signing)"
        + (f"; link faults lost {st['tx_lost']:.0f} out, {st['rx_lost']:.0f} in" if link_faults else ""),
        flush=True,
    )
    return 0


def _banner(args: argparse.Namespace, n: int, scenario, speed: float | None) -> str:
    """The first line: how many UAVs as which autopilot, the pace, the day, paused, clouds."""
    day_s = scenario.fleet.n_hours * 3600.0
    pace = (
        "as fast as possible"
        if speed is None
        else f"{speed:g}x (the {day_s / 3600:g} h day in {day_s / speed:.0f} s)"
    )
    clouds = (
        f", clouds {' '.join(args.cloud)} (harvest factors by hour: "
        f"{' '.join(f'{x:g}' for x in scenario.solar.cloud_factor)})"
        if args.cloud
        else ""
    )
    paused = ", clock paused until MISSION_START" if args.start_paused else ""
    return (
        f"uav-twin twin: {n} UAVs as {args.autopilot}, speed {pace}, day {scenario.site.date}{paused}{clouds}"
    )
