"""``uav-twin sweep``: a grid of plans, fleet sizings, trainings or flown days as Ray tasks, into one
tidy table; ``--plot DIR`` draws its standard figures."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uav_twin.commands.common import add_quiet


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a grid of plan / size / train / run cells on Ray -> DIR/results.parquet and .csv",
        description="Run every cell of a sweep file's grid as a Ray task (embedded on this machine, or on a "
        "cluster with --address), one row per cell in DIR/results.parquet and DIR/results.csv.  Repeating "
        "the command resumes: finished cells are not run again.  A failing cell is recorded with its "
        "one-line error and the rest go on.  Format: docs/sweep.md; example: examples/sweep-small.toml.",
    )
    p.add_argument("file", nargs="?", metavar="SWEEP.toml", help="the sweep file")
    p.add_argument("--out", metavar="DIR", help="results folder (rows.jsonl, results.*, models/, runs/)")
    p.add_argument(
        "--address", metavar="auto|HOST:PORT", help="join a running Ray cluster (default: embedded)"
    )
    p.add_argument(
        "--workers",
        type=int,
        metavar="K",
        help="cells at once (default: this machine's CPUs / a cell's CPUs)",
    )
    p.add_argument("--retry-failed", action="store_true", help="run the cells that failed before again")
    p.add_argument("--plot", metavar="DIR", help="draw the figures of the sweep in DIR (runs nothing)")
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from uav_twin.twin.model.errors import UavTwinError

    if args.plot:
        if args.file or args.out:
            raise UavTwinError("--plot DIR draws an existing sweep: give no sweep file or --out with it")
        from uav_twin.tools.sweep.figures import write_figures

        for f in write_figures(Path(args.plot)):
            print(f"wrote {f}")
        return 0
    if not args.file or not args.out:
        raise UavTwinError("give a sweep file and --out DIR (or --plot DIR), e.g. examples/sweep-small.toml")
    if args.workers is not None and args.workers < 1:
        raise UavTwinError(f"--workers: expected at least 1, got {args.workers}")
    from uav_twin.tools.sweep.engine import check_address, run_sweep
    from uav_twin.tools.sweep.spec import load_sweep

    spec = load_sweep(args.file)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UavTwinError(f"--out {out}: a file; give a folder")
    check_address(args.address)
    cells = spec.cells()
    say = (lambda *a, **k: None) if args.quiet else print
    say(f"sweep {spec.path.name}: {len(cells)} cells of '{spec.kind}' -> {out}", file=sys.stderr, flush=True)
    bar = None if args.quiet else _Progress()
    try:
        res = run_sweep(
            spec,
            out,
            address=args.address,
            workers=args.workers,
            retry_failed=args.retry_failed,
            progress=bar,
        )
    finally:
        if bar is not None:
            bar.close()
    say(
        f"sweep: {res.cells} cells, {res.ran} run now in {res.wall_s:.1f} s, {res.skipped} done before, "
        f"{res.failed} failed -> {res.table} (and .parquet)"
    )
    if res.interrupted:
        print("sweep: interrupted; run the same command again to go on", file=sys.stderr)
        return 130
    return 1 if res.failed else 0


class _Progress:
    """A bar counting the cells run now (created when the engine says how many), failures printed."""

    def __init__(self) -> None:
        self.bar = None

    def __call__(self, row: dict | None, done: int, todo: int) -> None:
        from tqdm import tqdm

        if row is None:  # the start: the cells to run now
            self.bar = tqdm(total=todo, desc="cells", unit="cell", file=sys.stderr)
            return
        self.bar.update(1)
        if row.get("status") != "ok":
            self.bar.write(f"cell {row['cell']} failed: {row.get('error', '')}", file=sys.stderr)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
