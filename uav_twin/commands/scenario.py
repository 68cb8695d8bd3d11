"""``uav-twin scenario``: show, check or write a scenario file."""

from __future__ import annotations

import argparse

from uav_twin.twin.model.scenario import field_docs, load_scenario, save_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "scenario",
        help="show, check or write a scenario (defaults: paper Table I)",
        description="show: every parameter with its value, unit and meaning; check: load a scenario file "
        "and say whether it is valid (one line naming the bad field if not); init: write the defaults "
        "(the paper's Table I) to --out as TOML or JSON to edit. Every verb's --scenario takes such a file "
        "or a shipped name (paper, city).",
    )
    p.add_argument(
        "action", choices=["show", "check", "init"], help="show values, check a file, write defaults"
    )
    p.add_argument("--scenario", metavar="FILE", help="TOML or JSON scenario (default: built-in)")
    p.add_argument("--out", metavar="FILE", help="with init: where to write (.toml or .json)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    if args.action == "init":
        if not args.out:
            from uav_twin.twin.model.errors import UavTwinError

            raise UavTwinError("scenario init needs --out FILE (.toml or .json)")
        save_scenario(sc, args.out)
        print(f"wrote {args.out}")
        return 0
    if args.action == "check":
        print(f"{args.scenario or 'built-in scenario'}: ok ({sc.fleet.n_uavs} UAVs, {sc.fleet.n_hours} h)")
        return 0
    data = sc.to_dict()
    for name, _default, unit, doc in field_docs():
        sec, key = name.split(".")
        val = data[sec][key]
        text = str(val) if not isinstance(val, list) or len(val) < 8 else f"[{len(val)} values]"
        print(f"{name:28s} {text:>14s} {unit:9s} {doc}")
    return 0
