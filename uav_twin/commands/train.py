"""``uav-twin train``: train a P3 actor (paper Sec. IV-B, Fig. 3) with a learner's preset."""

from __future__ import annotations

import argparse
import dataclasses

from uav_twin.commands.common import add_quiet

# TrainRun field -> the flag that sets it
RUN_FLAGS = {
    "episodes": "--episodes",
    "seed": "--seed",
    "eval_every": "--eval-every",
    "checkpoint_every": "--checkpoint-every",
    "time_limit_s": "--time-limit",
    "threads": "--threads",
}


def register(sub: argparse._SubParsersAction) -> None:
    from uav_twin.policies.actor.learners import PRESETS, add_config_flags
    from uav_twin.policies.actor.run import TrainRun

    p = sub.add_parser(
        "train",
        help="train the DDPG planner (P3) -> a model folder for 'uav-twin plan --policy ddpg --model DIR'",
        description=(
            "Train a DDPG actor on the hourly P3 environment: --preset table-ii is the paper's DDPG "
            "(Table II), --preset model-pi the model-based policy iteration with a DDPG actor "
            "(docs/mbpi.md).  Writes episodes.csv, eval.csv, checkpoint/ (re-running with the same "
            "--out resumes), actor.pt + meta.json (the model), model.zip and convergence.png."
        ),
    )
    p.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default="table-ii",
        help=(
            "table-ii = the paper's DDPG, Table II (default); model-pi = model-based policy iteration "
            "with a DDPG actor (docs/mbpi.md).  Learner flags given explicitly override the preset"
        ),
    )
    p.add_argument("--scenario", help="scenario .toml/.json (default: the paper's)")
    p.add_argument(
        "--family",
        metavar="FAMILY.toml",
        help="train a generalist over a family of scenarios (domain randomisation: each training day a "
        "member drawn from the family, seeded by --seed; the actor sees the scenario's parameters; "
        "docs/p3.md); 'default' is the shipped family",
    )
    p.add_argument("--uavs", type=int, help="fleet size N (overrides fleet.n_uavs)")
    p.add_argument("--mapping", help="P2 mapping .json (default: the shipped default mapping)")
    p.add_argument("--c1", type=float, help="r3 reward per UAV on the ground where landing pays (reward.c1)")
    p.add_argument("--c2", type=float, help="r3 reward per UAV charging where charging pays (reward.c2)")
    p.add_argument(
        "--energy-weight",
        type=float,
        default=1.0,
        help="weight of C x (harvest - consumption) in r3 (reward.energy_weight; default 1, 0 = the paper's)",
    )
    p.add_argument(
        "--workers",
        type=int,
        metavar="K",
        help="with --family: train K seeds (--seed .. --seed + K - 1) at once as Ray tasks embedded on this "
        "machine, one CPU each, into OUT/seed-S; OUT gets the best seed's model (default 1: this process)",
    )
    fields = {f.name: f for f in dataclasses.fields(TrainRun)}
    for name, fl in RUN_FLAGS.items():
        f = fields[name]
        kind = float if name == "time_limit_s" else int
        tail = "" if f.default is None else f" (default {f.default})"
        p.add_argument(fl, dest=name, type=kind, default=None, help=f"{f.metadata['doc']}{tail}")
    add_quiet(p)
    p.add_argument(
        "--no-repair", action="store_true", help="train without the feasibility repair (= --repair none)"
    )
    add_config_flags(p.add_argument_group("learner options (default: the preset's value)"))
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=run)


def _options(args: argparse.Namespace):
    """(learner config, TrainRun) from the flags; a bad value raises one line naming its flag."""
    from uav_twin.policies.actor.learners import config_from_flags
    from uav_twin.policies.actor.run import TrainRun
    from uav_twin.policies.common.config import ConfigError
    from uav_twin.twin.model.errors import UavTwinError

    if args.no_repair:
        if args.repair not in (None, "none"):
            raise UavTwinError(f"--no-repair and --repair {args.repair}: choose one")
        args.repair = "none"
    config = config_from_flags(args.preset, args)
    given = {name: getattr(args, name) for name in RUN_FLAGS if getattr(args, name) is not None}
    try:
        run = TrainRun(**given, progress=not args.quiet)
    except ConfigError as err:
        raise err.renamed(RUN_FLAGS.get(err.field, err.field)) from None
    return config, run


def _reward_overrides(args: argparse.Namespace) -> dict:
    over = {}
    for flag, field in (("c1", "reward.c1"), ("c2", "reward.c2"), ("energy_weight", "reward.energy_weight")):
        if getattr(args, flag) is not None:
            over[field] = getattr(args, flag)
    return over


def _run_family(args: argparse.Namespace, config, train_run) -> int:
    """``train --family``: a generalist over the family's members."""
    from uav_twin.policies.family.spec import load_family, with_reward
    from uav_twin.policies.family.train import check_family_config, train_family
    from uav_twin.policies.planners import default_mapping
    from uav_twin.twin.model.errors import UavTwinError
    from uav_twin.twin.model.mapping import load_mapping

    for flag in ("scenario", "uavs"):
        if getattr(args, flag) is not None:
            raise UavTwinError(f"--{flag} and --family: the family sets the scenario; choose one")
    check_family_config(config)
    family = with_reward(
        load_family(None if args.family == "default" else args.family), **_reward_overrides(args)
    )
    mapping = load_mapping(args.mapping) if args.mapping else default_mapping(family.n_max)[0]
    if (args.workers or 1) > 1:
        from uav_twin.policies.family.parallel import train_family_seeds

        res = train_family_seeds(family, mapping, args.out, config, train_run, args.workers)
    else:
        res = train_family(family, mapping, args.out, config, train_run)
    best = res["best"]
    if not args.quiet:
        print(
            f"train: {res['episodes']} episodes in {res['wall_s']:.0f} s over the family "
            f"{args.family}; kept the actor of episode {best['episode']} ({best['feasible_repair']} of "
            f"{best['members']} validation members feasible) -> {args.out}/actor.pt"
        )
    return 0


def run(args: argparse.Namespace) -> int:
    from uav_twin.commands.plan import load_inputs
    from uav_twin.policies.common.problem import make_problem
    from uav_twin.twin.model.errors import UavTwinError

    config, train_run = _options(args)
    if args.workers is not None and (args.workers < 1 or not args.family):
        raise UavTwinError("--workers K: K >= 1 seeds of a --family training (train --family FAMILY.toml)")
    if args.family:
        return _run_family(args, config, train_run)
    scenario, mapping, source = load_inputs(args)
    over = _reward_overrides(args)
    if over:
        scenario = scenario.override(**over)
    problem = make_problem(scenario, mapping, source)
    from uav_twin.policies.actor.train import train_actor

    res = train_actor(problem, args.out, config, train_run)
    best = res["best"]
    resumed = " (resumed)" if res["resumed"] else ""
    if best and best["objective"] > float("-inf"):
        found = f"best feasible objective {best['objective']:.1f} at episode {best['episode']}"
    else:
        found = "no feasible plan found yet (train longer)"
    if not args.quiet:
        print(
            f"train: {res['episodes']} episodes in {res['wall_s']:.0f} s{resumed}; {found} "
            f"-> {args.out}/actor.pt"
        )
    return 0
