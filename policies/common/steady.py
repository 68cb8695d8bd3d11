"""Steady-state days for any planner: fly the planner's day again and again until it repeats.

The exact planner chooses the start batteries of a steady-state day itself
(:mod:`policies.exact.periodic`).  Any other planner (greedy, rollout, a trained actor) gets one
by *fixed-point iteration*, which is what flying it every day would do: plan the day from full
batteries, start the next day from where it ended (each UAV its own end battery), and stop at
the first day whose end batteries dominate its start batteries
(:func:`twin.model.evaluate.steady_state_problems` is empty).  That day can then be flown forever.
Where a day breaks C3.1 / C3.2 on the way, or no day repeats within ``max_days``, there is no
steady state for this planner and fleet, and the error says which.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.evaluate import steady_state_problems
from uav_twin.twin.model.physics import GROUND

DayPlanner = Callable[[P3Problem], NDArray[np.int64]]
"""The planner's day [T, N] for a problem (whose ``start_wh`` is that day's start batteries)."""


@dataclass(frozen=True)
class SteadyDay:
    schedule: NDArray[np.int64]  # [T, N]
    start_wh: NDArray[np.float64]  # [N] batteries the day starts from, Wh
    end_wh: NDArray[np.float64]  # [N] where it ends, Wh
    days: int  # days flown until it repeated (1: the first day from full batteries already does)


def steady_state_day(
    problem: P3Problem, plan_day: DayPlanner, *, max_days: int = 60, name: str = "planner"
) -> SteadyDay:
    """The first day of repeated flying whose end batteries dominate its start (see module doc).

    Raises :class:`UavTwinError` (one line) where a day breaks a constraint or none repeats."""
    start = problem.initial_wh.copy()
    for day in range(1, max_days + 1):
        prob = problem.starting_from(start)
        sched = np.asarray(plan_day(prob), dtype=np.int64)
        ev = prob.evaluate(sched)
        if not ev.feasible:
            hours = sorted({t for t, _ in ev.c31_violations} | set(ev.c32_violations))
            raise UavTwinError(
                f"{name}: no steady state for N = {problem.n_uavs}: day {day} of flying it again from "
                f"the previous day's batteries breaks C3.1/C3.2 in hours {', '.join(map(str, hours[:6]))} "
                "(try --policy exact, or a larger fleet: 'uav-twin size')"
            )
        end = ev.battery_end_wh[-1]
        if (sched[-1] != GROUND).any():
            raise UavTwinError(
                f"{name}: no steady state: its day ends with uav{int(np.argmax(sched[-1] != GROUND))} in the "
                "air (a steady-state day ends on the ground; try --policy exact)"
            )
        if not steady_state_problems(start, end, sched[-1]):
            return SteadyDay(schedule=sched, start_wh=start, end_wh=end.copy(), days=day)
        start = np.minimum(end, problem.table.capacity_wh)
    raise UavTwinError(
        f"{name}: no steady state for N = {problem.n_uavs}: after {max_days} days its batteries still drift "
        "(try --policy exact)"
    )
