"""Pieces of argument parsing that several verbs share."""

from __future__ import annotations

import argparse


def add_fault_args(g: argparse._ArgumentGroup) -> None:
    """Link and vehicle fault flags of the twin (``uav-twin twin`` and the embedded twin of ``run``)."""
    g.add_argument("--loss", type=float, default=0.0, metavar="P", help="datagram loss probability")
    g.add_argument("--delay", type=float, default=0.0, metavar="MS", help="one-way delay, ms")
    g.add_argument("--jitter", type=float, default=0.0, metavar="MS", help="+- jitter on the delay, ms")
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
