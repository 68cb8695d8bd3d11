"""``uav-twin train``: train the Table II DDPG planner for P3 (paper Sec. IV-B, Fig. 3)."""

from __future__ import annotations

import argparse

PREACT_L2_DEFAULT = 0.01


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train the DDPG planner (P3) -> a model folder for 'uav-twin plan --policy ddpg --model DIR'",
        description=(
            "Train DDPG with the paper's Table II on the hourly P3 environment.  Writes episodes.csv, "
            "eval.csv, checkpoint/ (re-running with the same --out resumes), actor.pt + meta.json "
            "(the model), model.zip and convergence.png."
        ),
    )
    p.add_argument(
        "--preset",
        choices=("table-ii", "model-pi"),
        default="table-ii",
        help=(
            "table-ii = the paper's DDPG (default); model-pi = Table II networks and rates with the critic "
            "fitted to the actor's exact advantages on the known hourly model, the repair pull, battery "
            "order, exploration variance 0.05 with level switches (docs/p3.md).  "
            "Flags given explicitly override the preset"
        ),
    )
    p.add_argument("--scenario", help="scenario .toml/.json (default: the paper's)")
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
    p.add_argument("--episodes", type=int, default=3000, help="episodes to train in total (default 3000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--n-envs", type=int, default=16, help="episodes simulated in lockstep (default 16)")
    p.add_argument(
        "--gradient-steps", type=int, default=4, help="Table II updates per lockstep hour (default 4)"
    )
    p.add_argument(
        "--learning-starts",
        type=int,
        default=50,
        help="episodes of pure exploration before updates (default 50)",
    )
    p.add_argument("--eval-every", type=int, default=200, help="evaluate the true objective every K episodes")
    p.add_argument("--checkpoint-every", type=int, default=1000, help="checkpoint every K episodes")
    p.add_argument(
        "--time-limit", type=float, help="stop after this many minutes (the model is still written)"
    )
    p.add_argument(
        "--warm-start",
        choices=("none", "greedy"),
        default="none",
        help="greedy: seed the buffer with greedy demonstrations and clone them first (not the paper)",
    )
    p.add_argument(
        "--preact-l2",
        type=float,
        default=None,
        help=f"L2 penalty on the pre-tanh actor outputs (not Table II; default {PREACT_L2_DEFAULT}, 0 = off)",
    )
    p.add_argument(
        "--no-repair", action="store_true", help="train without the feasibility repair (pure paper)"
    )
    p.add_argument(
        "--repair",
        choices=("none", "floor", "promote", "promote-rollout"),
        default="floor",
        help=(
            "repair layer (not the paper): floor = swap dominated/unsafe levels and promote the fullest "
            "UAVs to meet the service floor (default); promote = also serve beyond the floor while the "
            "marginal users beat C x the energy given up this hour and the greedy baseline can still finish "
            "the day; promote-rollout = also where a greedy rollout of the rest of the day says serving "
            "pays; none = the paper (same as --no-repair)"
        ),
    )
    p.add_argument(
        "--order",
        choices=("index", "battery"),
        default=None,
        help=(
            "UAV order in the state and action: index = fixed (the paper, default); battery = fullest "
            "first, slot j acts for the j-th fullest UAV (the same MDP, permutation symmetry factored out)"
        ),
    )
    p.add_argument(
        "--store-action",
        choices=("applied", "chosen"),
        default=None,
        help=(
            "action kept in the replay buffer: applied = discretised, after the repair (default, the "
            "paper's wording); chosen = discretised as the actor + noise chose it, before the repair"
        ),
    )
    p.add_argument(
        "--target-discrete",
        action="store_true",
        help=(
            "bootstrap the critic from the discretised target action (the level the env applies) instead "
            "of the raw tanh output, which the critic never saw in the buffer (not Table II)"
        ),
    )
    p.add_argument(
        "--critic-target",
        choices=("td", "rollout-adv"),
        default=None,
        help=(
            "td = DDPG's one-step bootstrap (default, Table II); rollout-adv = the critic learns the "
            "actor's advantage r + gamma V(s') - V(s), both V run out exactly on the hourly model "
            "(not Table II)"
        ),
    )
    p.add_argument(
        "--repair-pull",
        type=float,
        default=None,
        help=(
            "L2 weight pulling the actor towards the level the repair applied where it overrode the "
            "actor (0 = off, default; not Table II)"
        ),
    )
    p.add_argument(
        "--explore-eps",
        type=float,
        default=None,
        help=(
            "chance per UAV slot and hour that exploration switches it to one of its other two levels "
            "(0 = off, default; model-pi: 0.03; not Table II)"
        ),
    )
    p.add_argument(
        "--preact-margin",
        type=float,
        default=None,
        help="apply --preact-l2 only beyond this |pre-tanh output| (0 = everywhere, default; model-pi: 2)",
    )
    p.add_argument(
        "--sil-weight",
        type=float,
        default=None,
        help=(
            "self-imitation: pull the actor towards the best feasible day its training episodes flew, "
            "while that beats its own day, with this weight (0 = off, default; model-pi: 1; not Table II)"
        ),
    )
    p.add_argument(
        "--explore-return",
        type=float,
        default=None,
        help=(
            "share of training episodes that fly the kept best day up to a random hour, make one joint "
            "move there and finish noise-free (Go-Explore; 0 = off, default; model-pi: 0.5; not Table II)"
        ),
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 or 2)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=run)


def _resolve_preset(args: argparse.Namespace) -> dict:
    """Fill the flags left unset from ``--preset``, then from the Table II defaults; returns the hp."""
    from uav_twin.policies.ddpg.agent import PRESETS, resolve_preset

    hp = dict(PRESETS[args.preset])
    base = {
        "order": "index",
        "store_action": "applied",
        "critic_target": "td",
        "repair_pull": 0.0,
        "preact_l2": PREACT_L2_DEFAULT,
        "explore_eps": 0.0,
        "preact_margin": 0.0,
        "sil_weight": 0.0,
        "explore_return": 0.0,
    }
    for name, value in resolve_preset(args.preset, vars(args), base).items():
        setattr(args, name, value)
    hp.update(
        preact_l2=args.preact_l2,
        store_action=args.store_action,
        target_discrete=args.target_discrete,
        critic_target=args.critic_target,
        repair_pull=args.repair_pull,
        explore_eps=args.explore_eps,
        preact_margin=args.preact_margin,
        sil_weight=args.sil_weight,
        explore_return=args.explore_return,
    )
    return hp


def run(args: argparse.Namespace) -> int:
    from uav_twin.commands.plan import load_inputs
    from uav_twin.policies.common.problem import make_problem
    from uav_twin.twin.errors import UavTwinError

    hp = _resolve_preset(args)

    if args.preact_l2 < 0:
        raise UavTwinError(f"--preact-l2: expected a penalty >= 0, got {args.preact_l2}")
    if args.repair_pull < 0:
        raise UavTwinError(f"--repair-pull: expected a weight >= 0, got {args.repair_pull}")
    if not 0 <= args.explore_eps <= 1:
        raise UavTwinError(f"--explore-eps: expected a probability in [0, 1], got {args.explore_eps}")
    if args.preact_margin < 0:
        raise UavTwinError(f"--preact-margin: expected a margin >= 0, got {args.preact_margin}")
    if args.sil_weight < 0:
        raise UavTwinError(f"--sil-weight: expected a weight >= 0, got {args.sil_weight}")
    if not 0 <= args.explore_return <= 1:
        raise UavTwinError(f"--explore-return: expected a probability in [0, 1], got {args.explore_return}")
    if args.learning_starts < 0:
        raise UavTwinError(f"--learning-starts: expected episodes >= 0, got {args.learning_starts}")
    for name in ("episodes", "n_envs", "gradient_steps", "eval_every", "checkpoint_every", "threads"):
        if getattr(args, name) < 1:
            raise UavTwinError(
                f"--{name.replace('_', '-')}: expected an integer >= 1, got {getattr(args, name)}"
            )
    if args.time_limit is not None and args.time_limit <= 0:
        raise UavTwinError(f"--time-limit: expected minutes > 0, got {args.time_limit}")
    scenario, mapping, source = load_inputs(args)
    over = {}
    for flag, field in (("c1", "reward.c1"), ("c2", "reward.c2"), ("energy_weight", "reward.energy_weight")):
        if getattr(args, flag) is not None:
            over[field] = getattr(args, flag)
    if over:
        scenario = scenario.override(**over)
    problem = make_problem(scenario, mapping, source)
    from uav_twin.policies.ddpg.train import train_ddpg

    res = train_ddpg(
        problem,
        args.out,
        episodes=args.episodes,
        seed=args.seed,
        n_envs=args.n_envs,
        gradient_steps=args.gradient_steps,
        repair="none" if args.no_repair else args.repair,
        eval_every=args.eval_every,
        learning_starts_episodes=args.learning_starts,
        checkpoint_every=args.checkpoint_every,
        time_limit_s=None if args.time_limit is None else args.time_limit * 60.0,
        progress=not args.quiet,
        threads=args.threads,
        warm_start=None if args.warm_start == "none" else args.warm_start,
        hp=hp,
        order=args.order,
    )
    best = res["best"]
    resumed = " (resumed)" if res["resumed"] else ""
    if best and best["objective"] > float("-inf"):
        found = f"best feasible objective {best['objective']:.1f} at episode {best['episode']}"
    else:
        found = "no feasible plan found yet (train longer)"
    print(
        f"train: {res['episodes']} episodes in {res['wall_s']:.0f} s{resumed}; {found} -> {args.out}/actor.pt"
    )
    return 0
