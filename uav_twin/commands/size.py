"""``uav-twin size``: how many UAVs a network needs, for one day and for good (steady state)."""

from __future__ import annotations

import argparse
import json
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "size",
        help="fleet sizing: the smallest fleet for one day and for every day (steady state)",
        description=(
            "Find the smallest fleet that flies the day from full batteries and the smallest that runs "
            "indefinitely (a steady-state day), each with the proof for one UAV fewer (the exact "
            "planner's relaxation is infeasible; the hours whose service floors cannot all be met)."
        ),
    )
    p.add_argument("--scenario", help="scenario .toml/.json (default: the paper's)")
    p.add_argument("--mapping", help="P2 mapping .json (default: the shipped default mapping)")
    p.add_argument("--max-uavs", type=int, default=64, help="largest fleet tried (default 64)")
    p.add_argument(
        "--months",
        metavar="A-B",
        help="year-round: one representative day (the 15th) per month A..B at the site (solar.model "
        "'clearsky' unless the scenario names one), as a table and a figure",
    )
    p.add_argument("--figure", help="--months: the figure to write (.png; default size-months.png)")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.set_defaults(func=run)


def _say(row) -> None:
    what = "steady state" if row.periodic else "one day    "
    verdict = {True: "flies", False: "cannot", None: "undecided"}[row.feasible]
    how = "greedy" if row.feasible and not row.bin_wh else f"{row.bin_wh:g} Wh bins"
    obj = f", objective {row.objective:.1f}" if row.objective is not None else ""
    hrs = (
        f"; floors of hours {', '.join(map(str, row.infeasible_hours))} cannot all be met"
        if row.infeasible_hours
        else ""
    )
    print(
        f"size: {what} N = {row.n_uavs:3d}: {verdict} ({how}{obj}{hrs}) [{row.time_s:.1f} s]",
        file=sys.stderr,
        flush=True,
    )


def run(args: argparse.Namespace) -> int:
    from uav_twin.commands.plan import load_inputs
    from uav_twin.policies.sizing import size_fleet
    from uav_twin.twin.model.errors import UavTwinError

    if args.max_uavs < 1:
        raise UavTwinError(f"--max-uavs: expected a fleet size >= 1, got {args.max_uavs}")
    args.uavs = None
    if args.months:
        from uav_twin.commands.size_months import run_months

        return run_months(args)
    scenario, mapping, _ = load_inputs(args)
    res = size_fleet(scenario, mapping, max_uavs=args.max_uavs, progress=None if args.json else _say)
    if args.json:
        print(json.dumps(res.to_dict(), indent=1))
        return 0
    for label, n in (
        ("one day from full batteries", res.one_day),
        ("for good (steady state)", res.perpetual),
    ):
        text = f"{n} UAVs" if n is not None else f"more than {args.max_uavs} UAVs"
        print(f"smallest fleet {label}: {text}")
    return 0
