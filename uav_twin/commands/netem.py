"""``uav-twin netem``: the twin's link impairment as a standalone UDP proxy in front of any vehicle."""

from __future__ import annotations

import argparse
import signal
import time

from uav_twin.commands.common import add_delay_args, add_quiet, link_faults


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "netem",
        help="a seeded lossy UDP proxy (loss, delay, duplication, reordering) in front of a vehicle",
        description="Relay MAVLink datagrams between a vehicle and a ground station with the twin's link "
        "impairment, each direction seeded: point the vehicle (a SITL autopilot, `uav-twin twin`) at "
        "--listen and the ground station listens at --forward; replies go back to the vehicle.  Runs until "
        "Ctrl-C, SIGTERM or --duration, then prints what each direction did.",
    )
    p.add_argument("--listen", type=int, required=True, metavar="PORT", help="UDP port the vehicle sends to")
    p.add_argument(
        "--forward",
        required=True,
        metavar="HOST:PORT",
        help="where the ground station listens, e.g. 127.0.0.1:14550",
    )
    p.add_argument(
        "--loss", type=float, default=0.0, metavar="P", help="datagram loss probability, both ways"
    )
    add_delay_args(p)
    p.add_argument("--duplicate", type=float, default=0.0, metavar="P", help="duplication probability")
    p.add_argument("--reorder", type=float, default=0.0, metavar="P", help="reordering probability")
    p.add_argument("--seed", type=int, default=0, help="seed of the impairment (the way back uses seed + 1)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S wall seconds")
    add_quiet(p)
    p.set_defaults(func=run)


def parse_forward(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); one line if it is not that."""
    from uav_twin.twin.model.errors import UavTwinError

    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UavTwinError(f"--forward {text}: expected HOST:PORT, e.g. 127.0.0.1:14550")
    return host, int(port)


def run(args: argparse.Namespace) -> int:
    from uav_twin.twin.emulator.netproxy import NetemProxy
    from uav_twin.twin.model.errors import UavTwinError

    if not 0 < args.listen < 65536:
        raise UavTwinError(f"--listen {args.listen}: expected a UDP port 1-65535")
    if args.duration is not None and args.duration <= 0:
        raise UavTwinError(f"--duration {args.duration}: expected a positive number of seconds")
    faults = link_faults(args)
    proxy = NetemProxy(args.listen, parse_forward(args.forward), faults, args.seed)
    old = {s: signal.signal(s, lambda *_: proxy.stop()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if not args.quiet:
            print(
                f"netem: udp 127.0.0.1:{proxy.listen_port} <-> {proxy.forward[0]}:{proxy.forward[1]} "
                f"(loss {faults.loss:g}, delay {faults.delay:g} +- {faults.jitter:g} ms, duplicate "
                f"{faults.duplicate:g}, reorder {faults.reorder:g}, seed {args.seed})",
                flush=True,
            )
        until = None if args.duration is None else time.monotonic() + args.duration
        proxy.serve(until)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if not args.quiet:
        st = proxy.stats()
        for name, d in (("vehicle -> ground", st.up), ("ground -> vehicle", st.down)):
            print(
                f"netem: {name}: {d.passed} passed, {d.dropped} lost, {d.duplicated} duplicated, "
                f"{d.reordered} reordered",
                flush=True,
            )
    return 0
