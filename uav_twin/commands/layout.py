"""``uav-twin layout LOG.mcap --out FILE``: a Foxglove layout for that log's fleet and topics."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "layout",
        help="write a Foxglove layout for a run's MCAP log (its whole fleet, only the topics it holds)",
        description="Read the channels of LOG.mcap and write a Foxglove layout (JSON, for Foxglove's or "
        "Lichtblick's 'Import layout') with the map of every UAV, the 3D scene, the battery of the plan's "
        "model and the vehicle's own, the altitude (level), the harvest and the events, naming only the "
        "topics the log holds, for any fleet size. 'uav-twin run' writes one beside its log.",
    )
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("--out", metavar="FILE", help="the layout to write (default: LOG.layout.json)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from uav_twin.tools.foxglove_layout import write_log_layout
    from uav_twin.twin.model.errors import UavTwinError

    log = Path(args.log)
    out = Path(args.out) if args.out else log.with_suffix(".layout.json")
    if out.is_dir():
        raise UavTwinError(f"--out {out}: a folder; give a file name such as {out / 'layout.json'}")
    write_log_layout(log, out)
    print(f"wrote {out}")
    return 0
