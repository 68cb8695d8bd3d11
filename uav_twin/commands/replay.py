"""``uav-twin replay``: placeholder until its issue lands."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="(not yet available)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from twin.errors import UavTwinError

    raise UavTwinError("'replay' is not available in this build yet")
