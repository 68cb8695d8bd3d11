"""``uav-twin replay``: the summary and plots from an MCAP log alone; --serve streams it to Foxglove."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uav_twin.commands.common import add_quiet


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="recompute a run's summary and plots from its MCAP log; --serve streams it to Foxglove",
        description="Reads LOG.mcap alone: prints the summary table, writes summary.json and PNG plots "
        "(battery, levels, serving, harvest) to --out; with --serve, streams the log through the "
        "Foxglove WebSocket server.",
    )
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("--out", metavar="DIR", help="folder for summary.json and plots (default: LOG.replay/)")
    p.add_argument("--serve", action="store_true", help="stream the log via the Foxglove WebSocket server")
    p.add_argument("--speed", type=float, default=60.0, help="--serve: simulated seconds per wall second")
    p.add_argument("--port", type=int, default=8765, help="--serve: WebSocket port")
    p.add_argument("--host", default="127.0.0.1", help="--serve: address to bind")
    p.add_argument("--loop", action="store_true", help="--serve: start over at the end")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from uav_twin.tools.replay import (
        comparable,
        format_summary,
        replay_log,
        serve,
        write_plots,
        write_replay_outputs,
    )
    from uav_twin.twin.model.errors import UavTwinError

    log = Path(args.log)
    if args.speed <= 0:
        raise UavTwinError(f"--speed: expected a positive number, got {args.speed}")
    rep = replay_log(log)
    if rep.truncated and not args.quiet:
        print(
            f"uav-twin replay: warning: {log} is truncated ({rep.truncated}); replayed up to its last whole "
            f"chunk ({rep.messages} messages, to {_last_hour(rep):.2f} h of the day)",
            file=sys.stderr,
        )
    out = Path(args.out) if args.out else log.with_suffix(".replay")
    path = write_replay_outputs(rep, out)
    files = [] if args.no_plots else write_plots(rep, out)
    if not args.quiet:
        print(format_summary(rep.summary))
        same = rep.live_summary is not None and comparable(rep.live_summary) == comparable(rep.summary)
        live = (
            "no live summary in the log"
            if rep.live_summary is None
            else ("equals the live summary" if same else "DIFFERS from the live summary")
        )
        print(f"summary: {path} ({live}); plots: {', '.join(f.name for f in files) or 'none'}")
    if args.serve:

        def ready(port: int) -> None:
            print(
                f"serving {log} on ws://{args.host}:{port} at {args.speed:g}x: playback starts when a "
                "Foxglove client subscribes (Ctrl-C to stop)",
                file=sys.stderr,
                flush=True,
            )

        sent = serve(
            log, speed=args.speed, host=args.host, port=args.port, loop=args.loop, linger=True, on_ready=ready
        )
        print(f"streamed {sent} messages", file=sys.stderr)
    return 0


def _last_hour(rep) -> float:
    ts = [s.t[-1] for s in rep.day.alt if s.t]
    return max(ts) / 3600.0 if ts else 0.0
