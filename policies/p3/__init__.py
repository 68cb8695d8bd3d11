"""The P3 environment of the seed paper, Sec. IV-B (gymnasium), batched in numpy."""

from uav_twin.policies.p3.env import (
    P3Batch,
    P3Env,
    action_to_levels,
    observe,
    repair_levels,
)

__all__ = ["P3Batch", "P3Env", "action_to_levels", "observe", "repair_levels"]
