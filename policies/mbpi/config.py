"""Every option of the model-based policy-iteration learner (``mbpi``), with its default.

``MODEL_PI`` (the ``model-pi`` preset) is ``MBPIConfig()``: Table II's networks, optimiser,
rates, batch, buffer, gamma, tau and clipping, and the options below (docs/mbpi.md).  The
fields inherited from :class:`~uav_twin.policies.ddpg.config.DDPGConfig` that model-pi sets
otherwise are declared again here with their model-pi default.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from uav_twin.policies.common.config import at_least, one_of, option, redefault, within
from uav_twin.policies.ddpg.config import DDPGConfig

CRITIC_TARGETS = ("td", "rollout-adv")


@dataclass(frozen=True)
class MBPIConfig(DDPGConfig):
    """Model-based policy iteration with a DDPG actor (docs/mbpi.md)."""

    NAME: ClassVar[str] = "mbpi"

    # inherited, with model-pi's values: a constant small noise, battery order, a pre-tanh penalty
    noise_var: float = redefault(DDPGConfig, "noise_var", 0.05)
    noise_var_min: float = redefault(DDPGConfig, "noise_var_min", 0.05)
    order: str = redefault(DDPGConfig, "order", "battery")
    preact_l2: float = redefault(DDPGConfig, "preact_l2", 0.1)
    preact_margin: float = redefault(DDPGConfig, "preact_margin", 2.0)
    # the model-based learner's own
    critic_target: str = option(
        "rollout-adv",
        "rollout-adv: the critic learns the actor's exact advantage r + gamma V(s') - V(s), V run out on "
        "the known hourly model; td: DDPG's one-step bootstrap",
        one_of(*CRITIC_TARGETS),
    )
    refresh_every: int = option(
        500,
        "rollout-adv: updates between re-running every stored target under the actor",
        at_least(1, "an integer"),
    )
    actor_share: float = option(
        0.1, "rollout-adv: share of each refresh cycle, at its end, in which the actor learns", within(0, 1)
    )
    repair_pull: float = option(
        3.0, "L2 weight pulling the actor to the level the repair applied where it overrode it", at_least(0)
    )
    explore_eps: float = option(
        0.03, "chance per slot and hour that exploration switches it to another level", within(0, 1)
    )
    sil_weight: float = option(
        1.0, "self-imitation weight: pull to the best day flown while it beats the actor's own", at_least(0)
    )
    explore_return: float = option(
        0.5, "share of episodes that fly the kept day to a random hour and make one joint move", within(0, 1)
    )


MODEL_PI = MBPIConfig()
