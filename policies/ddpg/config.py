"""Every option of the paper's DDPG learner, with its default, meaning and what it accepts.

``TABLE_II`` (the ``table-ii`` preset) is ``DDPGConfig()``: Table II of the seed paper, with its
gradient threshold of 1 as a global-norm clip (which stable-baselines3's DDPG lacks), on the P3
environment with the floor repair (not the paper: without it every plan trained here breaks a
constraint) and the paper's fixed UAV order.  The switches after ``order`` are stated options
beyond the paper, all off here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from uav_twin.policies.common.config import Config, above, at_least, one_of, option, within
from uav_twin.policies.p3.env import ORDERS, REPAIR_MODES

STORE_ACTIONS = ("applied", "chosen", "raw")
START_CHOICES = ("full", "random", "steady")
WARM_STARTS = ("none", "greedy", "rollout", "generalist", "best")


@dataclass(frozen=True)
class DDPGConfig(Config):
    """The paper's DDPG (Sec. IV-B, Table II) on stable-baselines3, as run on P3."""

    NAME: ClassVar[str] = "ddpg"

    # Table II
    net_arch: tuple[int, ...] = option(
        (400, 400), "hidden layer widths of actor and critic (ReLU; the actor's output is tanh)"
    )
    learning_rate: float = option(1e-4, "Adam learning rate of actor and critic", above(0))
    weight_decay: float = option(1e-4, "L2 regularisation lambda (Adam weight decay)", at_least(0))
    max_grad_norm: float = option(1.0, "gradient threshold: clip each update's global L2 norm", above(0))
    tau: float = option(0.001, "target smoothing factor, one soft update per update", within(0, 1))
    batch_size: int = option(512, "mini-batch size, transitions", at_least(1, "an integer"))
    buffer_size: int = option(1_000_000, "experience buffer capacity, transitions", at_least(1, "an integer"))
    gamma: float = option(0.99, "discount factor per hour", within(0, 1))
    noise_var: float = option(
        1.5, "exploration noise variance at the start, in the relaxed action's units", at_least(0)
    )
    noise_decay: float = option(
        1e-4, "per environment step: var <- max(noise_var_min, var (1 - noise_decay))", within(0, 1)
    )
    noise_var_min: float = option(0.2, "the noise variance's floor", at_least(0))
    # how the learner runs on P3 (not hyperparameters of Table II)
    n_envs: int = option(
        16, "days simulated in lockstep (each hour adds n_envs transitions)", at_least(1, "an integer")
    )
    gradient_steps: int = option(4, "updates per lockstep hour", at_least(1, "an integer"))
    learning_starts: int = option(
        50, "episodes of exploration before the first update", at_least(0, "an integer")
    )
    reward_scale: float = option(0.01, "factor on the reward the critic learns", above(0))
    repair: str = option(
        "floor",
        "feasibility repair the env applies (not the paper; 'none' is the paper's, see docs/p3.md)",
        one_of(*REPAIR_MODES),
    )
    order: str = option(
        "index",
        "UAV order in state and action: index (the paper) or battery (fullest first)",
        one_of(*ORDERS),
    )
    start_battery: str = option(
        "full",
        "batteries a training day starts from: full (the scenario's), random (each UAV 10-100 % of "
        "capacity, drawn per day: an actor for any start) or steady (the rollout planner's steady-state "
        "start, the day ending on the ground at least as full: an actor for plan --periodic)",
        one_of(*START_CHOICES),
    )
    # stated options beyond Table II
    store_action: str = option(
        "applied",
        "action kept in the buffer: applied (discretised, after the repair: the paper's wording), "
        "chosen (discretised, before the repair) or raw (SB3's continuous action)",
        one_of(*STORE_ACTIONS),
    )
    target_discrete: bool = option(
        False, "bootstrap the critic from the target actor's action snapped to its level centre"
    )
    preact_l2: float = option(0.0, "L2 weight on the actor's pre-tanh outputs (0 = off)", at_least(0))
    preact_margin: float = option(0.0, "preact_l2 applies beyond this |pre-tanh output| only", at_least(0))
    warm_start: str = option(
        "none",
        "greedy: clone greedy demonstrations and fit the critic to them first; rollout / generalist / "
        "best: the same with one day, the rollout planner's / the shipped generalist's (--model family) / "
        "the better of the two, improved by pairwise exchange, which self-imitation then starts from "
        "(one scenario)",
        one_of(*WARM_STARTS),
    )
    dagger_rounds: int = option(
        0,
        "--family with the greedy warm start: rounds of DAgger after the cloning (the actor flies drawn "
        "members, greedy through the repair labels every state it visits, the actor is fitted again)",
        at_least(0, "an integer"),
    )


TABLE_II = DDPGConfig()
