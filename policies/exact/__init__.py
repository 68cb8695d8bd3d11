"""Exact P3 planner: an integer flow of N identical UAVs through (hour, level, battery bin), HiGHS."""

from uav_twin.policies.exact.flow import FlowModel, build_flow
from uav_twin.policies.exact.solve import ExactResult, infeasible_hours, solve_exact

__all__ = ["ExactResult", "FlowModel", "build_flow", "infeasible_hours", "solve_exact"]
