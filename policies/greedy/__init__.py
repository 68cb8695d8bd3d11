"""The greedy baseline: serve with the fullest batteries, charge where charging pays, land otherwise."""

from uav_twin.policies.greedy.greedy import greedy_levels, greedy_schedule

__all__ = ["greedy_levels", "greedy_schedule"]
