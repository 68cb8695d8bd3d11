"""``uav-twin p2``: the hourly served-users mapping (paper sub-problem P2) as a mapping file."""

from __future__ import annotations

import argparse

from uav_twin.commands.common import add_quiet


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "p2",
        help="place serving UAVs (P2): served users and waypoints per hour and m -> mapping.json",
        description=(
            "For every hour and every m = 0..N serving UAVs, place the UAVs to serve the most users "
            "(two-stage SINR OFDMA association) and write the uav-twin.mapping/1 file that 'plan' uses."
        ),
    )
    p.add_argument("--scenario", help="scenario .toml/.json (default: the paper's)")
    p.add_argument("--uavs", type=int, help="fleet size N: m = 0..N (default fleet.n_uavs)")
    p.add_argument(
        "--method",
        choices=("greedy", "ddpg", "best", "random"),
        default="greedy",
        help="placement: greedy = default optimiser; ddpg = the paper's DDPG; best = per cell the better "
        "of both; random = baseline (default greedy)",
    )
    p.add_argument(
        "--ddpg-steps",
        type=int,
        default=2000,
        help="ddpg/best: training steps per (hour, m); about 5-10 ms a step here, so restrict with "
        "--hours/--uavs (default 2000)",
    )
    p.add_argument("--hours", help="only these hours, e.g. '9' or '5-12' (others get 0 users)")
    p.add_argument("--figures", metavar="DIR", help="also write the P2 figures (PNG) into DIR")
    p.add_argument(
        "--figure-hour", type=int, default=None, help="hour of the coverage figure (default: busiest)"
    )
    p.add_argument(
        "--workers",
        type=int,
        help="processes computing the hours in parallel (default: every core on a city-sized area, else 1)",
    )
    add_quiet(p)
    p.add_argument("--out", required=True, help="mapping file to write (.json)")
    p.set_defaults(func=run)


def _parse_hours(text: str | None, T: int) -> list[int] | None:
    from uav_twin.twin.model.errors import UavTwinError

    if text is None:
        return None
    out: set[int] = set()
    try:
        for part in text.split(","):
            a, _, b = part.strip().partition("-")
            lo, hi = int(a), int(b) if b else int(a)
            out.update(range(lo, hi + 1))
    except ValueError:
        raise UavTwinError(f"--hours: expected hours like '9' or '5-12,17', got {text!r}") from None
    if not out or min(out) < 0 or max(out) >= T:
        raise UavTwinError(f"--hours: hours must lie in 0..{T - 1}, got {text!r}")
    return sorted(out)


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from tqdm import tqdm

    from uav_twin.policies.p2.mapping import compute_mapping, default_workers
    from uav_twin.twin.model.errors import UavTwinError
    from uav_twin.twin.model.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.uavs is not None:
        if args.uavs < 1:
            raise UavTwinError(f"--uavs: expected a fleet size >= 1, got {args.uavs}")
        scenario = scenario.override(**{"fleet.n_uavs": args.uavs})
    if args.ddpg_steps < 1:
        raise UavTwinError(f"--ddpg-steps: expected a positive step count, got {args.ddpg_steps}")
    out = Path(args.out)
    if out.exists() and out.is_dir():
        raise UavTwinError(f"--out: {out} is a folder; pass a file name such as mapping.json")
    hours = _parse_hours(args.hours, scenario.fleet.n_hours)
    if args.workers is not None and args.workers < 1:
        raise UavTwinError(f"--workers: expected at least 1 process, got {args.workers}")
    if args.method in ("ddpg", "best"):
        import torch

        torch.set_num_threads(1)
    with tqdm(
        total=scenario.fleet.n_hours, desc="p2 hours", unit="h", disable=args.quiet, file=sys.stderr
    ) as bar:
        mapping = compute_mapping(
            scenario,
            method=args.method,
            ddpg_steps=args.ddpg_steps,
            hours=hours,
            progress=bar.update,
            workers=default_workers(scenario) if args.workers is None else args.workers,
        )
    mapping.save(out)
    say = (lambda *a: None) if args.quiet else print
    say(
        f"wrote {out}: {mapping.n_hours} hours x m = 0..{mapping.max_uavs} ({args.method}, "
        f"{mapping.meta['compute_s']:.1f} s)"
    )
    if args.figures:
        from uav_twin.tools.p2_figures import write_figures

        for path in write_figures(scenario, mapping, args.figures, hour=args.figure_hour):
            say(f"wrote {path}")
    return 0
