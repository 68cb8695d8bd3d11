"""Pieces of argument parsing that several verbs share."""

from __future__ import annotations

import argparse

QUIET_HELP = "print nothing but errors (no progress bar, no table, no warnings)"


def add_quiet(p: argparse.ArgumentParser) -> None:
    """``--quiet``: the one meaning every verb gives it."""
    p.add_argument("--quiet", action="store_true", help=QUIET_HELP)


def add_delay_args(g: argparse._ArgumentGroup | argparse.ArgumentParser) -> None:
    """``--delay S`` / ``--jitter S``: a link's one-way delay and its +- jitter, seconds (in ms in
    :func:`link_faults`)."""
    g.add_argument("--delay", type=float, default=0.0, metavar="S", help="one-way delay, s (e.g. 0.02)")
    g.add_argument("--jitter", type=float, default=0.0, metavar="S", help="+- jitter on the delay, s")


def link_faults(args: argparse.Namespace):
    """The :class:`twin.emulator.netem.LinkFaults` of ``--loss``, ``--delay S``, ``--jitter S``,
    ``--duplicate`` and ``--reorder`` (its delays in ms)."""
    from uav_twin.twin.emulator.netem import LinkFaults

    return LinkFaults(
        loss=args.loss,
        delay=args.delay * 1000.0,
        jitter=args.jitter * 1000.0,
        duplicate=args.duplicate,
        reorder=args.reorder,
    )


def add_fault_args(g: argparse._ArgumentGroup) -> None:
    """Link and vehicle fault flags of the twin (``uav-twin twin`` and the embedded twin of ``run``)."""
    g.add_argument("--loss", type=float, default=0.0, metavar="P", help="datagram loss probability")
    add_delay_args(g)
    g.add_argument("--duplicate", type=float, default=0.0, metavar="P", help="duplication probability")
    g.add_argument("--reorder", type=float, default=0.0, metavar="P", help="reordering probability")
    g.add_argument(
        "--faulty-uavs", metavar="I,J", help="0-based vehicle indices the link faults apply to (default: all)"
    )
    g.add_argument("--fault-seed", type=int, default=0, metavar="N", help="seed of the link faults")
    g.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="SPEC",
        help="scheduled vehicle fault, e.g. uav=2,at=10:30,battery=0.5 | battery=off | motor=off|ok "
        "(0-based uav index; repeatable; see docs/twin.md)",
    )
    g.add_argument(
        "--cloud",
        action="append",
        default=[],
        metavar="H1-H2=F",
        help="a cloud layer: hours H1..H2-1 harvest F times the clear sky (on top of the scenario's "
        "solar.cloud_factor; repeatable), e.g. 11-14=0.3",
    )
