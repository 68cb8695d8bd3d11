"""The P3 environment of the seed paper, Sec. IV-B (gymnasium), batched in numpy, and its day loop."""

from uav_twin.policies.p3.day import Flight, fly
from uav_twin.policies.p3.env import (
    P3Batch,
    P3Env,
    action_to_levels,
    level_to_action,
    observe,
    repair_levels,
)

__all__ = [
    "Flight",
    "P3Batch",
    "P3Env",
    "action_to_levels",
    "fly",
    "level_to_action",
    "observe",
    "repair_levels",
]
