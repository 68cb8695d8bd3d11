"""Fortified rollout: a policy-improvement planner over the exact hourly model (not the paper)."""

from uav_twin.policies.p3.day import actor_base, base_day, greedy_base
from uav_twin.policies.rollout.fortified import (
    MOVES,
    BasePolicy,
    RolloutResult,
    joint_moves,
    rollout_schedule,
    sample_move,
)

__all__ = [
    "MOVES",
    "BasePolicy",
    "RolloutResult",
    "actor_base",
    "base_day",
    "greedy_base",
    "joint_moves",
    "rollout_schedule",
    "sample_move",
]
