"""Shared pieces of the P3 planners: the problem instance and a synthetic P2 mapping."""

from uav_twin.policies.common.problem import P3Problem, make_problem
from uav_twin.policies.common.synthetic import DEFAULT_MIN_SERVING, synthetic_mapping

__all__ = ["DEFAULT_MIN_SERVING", "P3Problem", "make_problem", "synthetic_mapping"]
