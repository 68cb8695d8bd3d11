"""``uav-twin plan``: the hourly charge/serve/land plan of the day (P3), as a plan file."""

from __future__ import annotations

import argparse
import sys

import numpy as np


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan",
        help="plan the day (P3): exact, ddpg, greedy or rollout -> plan.json for 'uav-twin run'",
        description="Plan each UAV's hourly level (ground / serve / charge) and write a full plan file.",
    )
    p.add_argument(
        "--policy",
        choices=("exact", "ddpg", "greedy", "rollout"),
        default="exact",
        help="planner (default exact); rollout: greedy improved by fortified rollout (seconds)",
    )
    p.add_argument(
        "--model",
        help="trained DDPG model folder (default: the shipped model, trained for the paper's scenario; "
        "'family': the shipped generalist, for any scenario of policies/data/family_default.toml; "
        "'steady': the shipped steady-state actor, for --periodic at N = 21 on the paper's scenario)",
    )
    p.add_argument("--scenario", help="scenario .toml/.json (default: the paper's)")
    p.add_argument("--mapping", help="P2 mapping .json (default: the shipped default mapping)")
    p.add_argument("--uavs", type=int, help="fleet size N (overrides fleet.n_uavs)")
    p.add_argument("--time-limit", type=float, default=120.0, help="exact: HiGHS time limit, s (default 120)")
    p.add_argument("--bin-wh", type=float, default=2.0, help="exact: battery bin, Wh (default 2)")
    p.add_argument(
        "--no-repair", action="store_true", help="ddpg: use the raw actor output (no feasibility repair)"
    )
    p.add_argument(
        "--repair",
        choices=("floor", "promote", "promote-rollout"),
        help="ddpg: repair mode (default: the one the model was trained with; see 'uav-twin train --repair')",
    )
    p.add_argument(
        "--refine",
        action="store_true",
        help="ddpg: improve the actor's day by fortified rollout with the actor as base (seconds)",
    )
    p.add_argument(
        "--samples",
        type=int,
        default=0,
        metavar="K",
        help="ddpg: also fly K noisy days of the actor side by side (through the repair and the planning "
        "shield) and keep the best by the evaluator (1024: a few seconds)",
    )
    p.add_argument(
        "--exchange",
        action="store_true",
        help="any planner: then improve the day by pairwise exchange (which UAV flies which part of the "
        "day; the hourly counts kept, about a second)",
    )
    p.add_argument(
        "--periodic",
        action="store_true",
        help="a steady-state day: start batteries chosen, the day ends on the ground at least as full, "
        "so it can be flown every day",
    )
    p.add_argument(
        "--start-from",
        metavar="FILE",
        help="start the day from where another ended: a plan (.json, its predicted end batteries), a run's "
        "summary.json or a flown log (.mcap, its measured end batteries)",
    )
    p.add_argument(
        "--days",
        type=int,
        default=1,
        metavar="K",
        help="plan K days on end (K x 24 hourly slots; each day its own sun, the scenario's demand and "
        "clouds every day unless it lists all K x 24 hours); default 1",
    )
    p.add_argument("--out", required=True, help="plan file to write (.json)")
    p.set_defaults(func=run)


def load_inputs(args: argparse.Namespace):
    """(scenario, mapping, mapping source) from --scenario / --uavs / --mapping."""
    from uav_twin.policies.planners import default_mapping
    from uav_twin.twin.model.errors import UavTwinError
    from uav_twin.twin.model.mapping import load_mapping
    from uav_twin.twin.model.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if getattr(args, "uavs", None) is not None:
        if args.uavs < 1:
            raise UavTwinError(f"--uavs: expected a fleet size >= 1, got {args.uavs}")
        scenario = scenario.override(**{"fleet.n_uavs": args.uavs})
    if getattr(args, "mapping", None):
        mapping, source = load_mapping(args.mapping), args.mapping
    else:
        mapping, source = default_mapping(scenario.fleet.n_uavs)
    from uav_twin.policies.common.problem import check_mapping

    check_mapping(scenario, mapping, source if args.mapping else "default mapping")
    return scenario, mapping, source


def end_batteries(path: str, scenario) -> list[float]:
    """[N] end batteries (Wh) of the plan (predicted), run summary or flown log (measured) at ``path``."""
    import json
    from pathlib import Path

    from uav_twin.twin.model.errors import UavTwinError

    p = Path(path)
    if not p.is_file():
        raise UavTwinError(
            f"--start-from {path}: file not found (a plan .json, a summary.json or a run's .mcap)"
        )
    if p.suffix.lower() == ".mcap":
        from uav_twin.tools.replay import replay_log

        ends = [float(u["battery_end_wh"]) for u in replay_log(p).summary["uavs"]]
    else:
        try:
            data = json.loads(p.read_text(encoding="utf-8", errors="replace"))
        except json.JSONDecodeError as err:
            raise UavTwinError(f"--start-from {path}: not valid JSON ({err})") from None
        fmt = data.get("format") if isinstance(data, dict) else None
        if fmt == "uav-twin.summary/1":
            ends = [float(u["battery_end_wh"]) for u in data["uavs"]]
        elif fmt == "uav-twin.plan/1":
            from uav_twin.missions.plan import plan_from_dict

            ends = [float(v) for v in plan_from_dict(data, source=path).evaluate().battery_end_wh[-1]]
        else:
            raise UavTwinError(
                f"--start-from {path}: neither a uav-twin plan nor a run summary (format {fmt!r})"
            )
    n = scenario.fleet.n_uavs
    if len(ends) != n:
        raise UavTwinError(
            f"--start-from {path}: holds {len(ends)} UAVs, this plan has {n} (pass --uavs {len(ends)})"
        )
    cap = scenario.battery.capacity_wh
    return [min(max(e, 0.0), cap) for e in ends]


def _train_command(args: argparse.Namespace, preset: str | None) -> str:
    """The ``uav-twin train`` line that trains a model (with ``preset``) for this plan's scenario."""
    parts = ["uav-twin train"] + ([f"--preset {preset}"] if preset else [])
    for flag, value in (("--scenario", args.scenario), ("--uavs", args.uavs), ("--mapping", args.mapping)):
        if value is not None:
            parts.append(f"{flag} {value}")
    return " ".join([*parts, "--out DIR"])


def _generalist_hint(prob) -> str:
    """'; or plan it now with --model family ...' where the shipped generalist's family holds the
    scenario (and its start batteries), else ''."""
    from uav_twin.policies.actor.model import load_meta
    from uav_twin.policies.family.spec import Family
    from uav_twin.policies.planners import FAMILY_DDPG_MODEL

    if not (FAMILY_DDPG_MODEL / "meta.json").is_file():
        return ""
    family = load_meta(FAMILY_DDPG_MODEL).family
    if family is None or Family.from_dict(family).outside(prob.scenario, prob.initial_wh):
        return ""
    return " (or plan it now with '--model family', the shipped generalist, whose family holds it)"


def run(args: argparse.Namespace) -> int:
    from uav_twin.missions.plan import make_plan
    from uav_twin.policies.actor.model import ScenarioMismatchError
    from uav_twin.policies.actor.plan import FamilyMismatchError
    from uav_twin.policies.common.problem import make_problem
    from uav_twin.policies.planners import make_schedule
    from uav_twin.twin.model.errors import UavTwinError
    from uav_twin.twin.model.evaluate import steady_state_problems

    if args.time_limit <= 0 or args.bin_wh <= 0:
        raise UavTwinError("--time-limit and --bin-wh: expected positive numbers")
    if args.periodic and args.start_from:
        raise UavTwinError("--periodic chooses its own start batteries: drop --start-from")
    scenario, mapping, source = load_inputs(args)
    if args.days != 1:  # the mapping repeats with the days (make_problem, make_plan)
        scenario = scenario.over_days(args.days)
    if mapping.max_uavs < scenario.fleet.n_uavs:
        print(
            f"uav-twin plan: note: the mapping covers m = 0..{mapping.max_uavs}: at most {mapping.max_uavs} "
            f"of the {scenario.fleet.n_uavs} UAVs serve at once, the others are spares",
            file=sys.stderr,
        )
    kw: dict = {"time_limit": args.time_limit, "bin_wh": args.bin_wh}
    if args.policy == "ddpg":
        if args.no_repair and args.repair:
            raise UavTwinError("--no-repair and --repair: choose one")
        if args.samples < 0:
            raise UavTwinError(f"--samples: expected K >= 0 noisy days, got {args.samples}")
        kw = {"model": args.model, "repair": "none" if args.no_repair else args.repair, "refine": args.refine}
        kw["samples"] = args.samples
    elif args.model or args.refine or args.samples:
        flag = "model" if args.model else "refine" if args.refine else "samples"
        raise UavTwinError(f"--{flag}: only used with --policy ddpg")
    if args.policy == "rollout":
        kw = {"progress": lambda line: print(line, file=sys.stderr, flush=True)}
    kw["exchange"] = args.exchange
    if scenario.fleet.n_hours > 24 and "progress" not in kw:
        kw["progress"] = lambda line: print(f"uav-twin plan: {line}", file=sys.stderr, flush=True)
    prob = make_problem(scenario, mapping)
    if args.start_from:
        prob = prob.starting_from(end_batteries(args.start_from, scenario))
    try:
        sched, info = make_schedule(
            args.policy, scenario, mapping, problem=prob, periodic=args.periodic, **kw
        )
    except ScenarioMismatchError as err:
        if isinstance(err, FamilyMismatchError):
            raise
        fix = _train_command(args, err.preset)
        hint = _generalist_hint(prob) if args.model is None else ""
        raise ScenarioMismatchError(err.model_dir, err.differences, fix=fix, hint=hint) from None
    start_wh = info.pop("start_wh", None if prob.start_wh is None else prob.start_wh.tolist())
    generator = {
        "policy": args.policy,
        "mapping": source,
        **{k: v for k, v in info.items() if isinstance(v, (int, float, str, bool, list)) or v is None},
    }
    plan = make_plan(scenario, mapping, sched, generator=generator, initial_wh=start_wh)
    plan.save(args.out)
    ev = plan.evaluate()
    hourly = info["objective"]  # the evaluator's, on the hourly table, from the plan's start batteries
    extra = ""
    if info.get("gap") is not None:
        extra = f", bound {info['bound']:.1f} (gap {info['gap']:.2%})"
    print(
        f"plan {args.policy}: N = {plan.n_uavs}, objective {hourly:.1f} (hourly model{extra}; "
        f"{ev.objective:.1f} predicted with the level legs to P2 positions), served "
        f"{ev.served_users.sum():.0f} users, C3.1/C3.2 violations {len(ev.c31_violations)}/"
        f"{len(ev.c32_violations)} -> {args.out}"
    )
    if info.get("samples"):
        best = info["best_sample_objective"]
        print(
            f"samples: {info['feasible_samples']} of {info['samples']} noisy days feasible, the best "
            f"{'-' if best is None else f'{best:.1f}'} against the actor's own day's "
            f"{info['deterministic_objective']:.1f}: kept {'the best' if info['sample_kept'] else 'its own'}"
            + (" (then exchanged)" if args.exchange else "")
        )
    if info.get("shielded_hours"):
        hours = ", ".join(f"{h:02d}:00" for h in info["shielded_hours"])
        print(
            f"uav-twin plan: the actor's day broke a constraint with and without its repair; planned "
            f"through the planning shield, which changed the hours {hours} (docs/p3.md)",
            file=sys.stderr,
        )
    if args.periodic:
        e0, e1 = np.asarray(plan.start_batteries()), ev.battery_end_wh[-1]
        print(
            f"steady state: starts {e0.min():.0f}-{e0.max():.0f} Wh (total {e0.sum():.0f}), ends "
            f"{e1.min():.0f}-{e1.max():.0f} Wh (total {e1.sum():.0f}) on the ground; tomorrow uav i flies "
            "the plan of uav generator.next_day[i]"
        )
        gaps = steady_state_problems(e0, e1, sched[-1])
        if gaps:
            print(f"uav-twin plan: warning: flown with its level legs, {gaps[0]}", file=sys.stderr)
    if not ev.feasible:
        print(
            f"uav-twin plan: warning: the {args.policy} plan breaks a constraint (see 'uav-twin evaluate')",
            file=sys.stderr,
        )
        return 1
    return 0
