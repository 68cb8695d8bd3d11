"""Steady-state days for any planner: fly the planner's day again and again until it repeats.

The exact planner chooses the start batteries of a steady-state day itself
(:mod:`policies.exact.periodic`).  Any other planner (greedy, rollout, a trained actor) gets one
by *fixed-point iteration*, which is what flying it every day would do: plan the day from full
batteries, start the next day from where it ended (each UAV its own end battery), and stop at
the first day whose end batteries dominate its start batteries
(:func:`twin.model.evaluate.steady_state_problems` is empty).  That day can then be flown forever.
Where a day breaks C3.1 / C3.2 on the way, or no day repeats within ``max_days``, there is no
steady state for this planner and fleet, and the error says which.

A planner that looks ahead (rollout, a refined actor) does better from a start it is given: its day
from greedy's steady-state start, planned under the end target "on the ground, the sorted batteries
dominating the start" (:meth:`P3Problem.steady_from`), is a steady-state day by construction
(:func:`steady_day_from`).  Left to itself it would spend what the next day needs: the rollout
planner's day from that start, planned without the target, ends below it at N = 21.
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

#: greedy's steady-state start is also tried scaled by these: a lower start leaves the day less to
#: give back (N = 21: 95.9 % of exact's steady state from the start itself, 96.4 % at 0.95, none at 0.9)
START_SCALES = (1.0, 0.95)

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


def steady_day_from(
    problem: P3Problem,
    plan_day: DayPlanner,
    start_wh: NDArray[np.float64],
    *,
    scales: tuple[float, ...] = START_SCALES,
    name: str = "planner",
) -> SteadyDay:
    """The best steady-state day ``plan_day`` plans from ``start_wh`` [N] Wh scaled by each of
    ``scales``, each under the end target of its own start (:meth:`P3Problem.steady_from`).

    Raises :class:`UavTwinError` (one line) where no scaled start gives a feasible day."""
    best: SteadyDay | None = None
    best_obj = -np.inf
    why = ""
    for a in scales:
        prob = problem.steady_from(np.asarray(start_wh, dtype=float) * a)
        sched = np.asarray(plan_day(prob), dtype=np.int64)
        ev = prob.evaluate(sched)
        if not ev.feasible:
            why = why or (ev.end_target or ["it breaks C3.1/C3.2"])[0]
            continue
        if ev.objective > best_obj:
            best_obj = ev.objective
            best = SteadyDay(sched, prob.initial_wh.copy(), ev.battery_end_wh[-1].copy(), days=1)
    if best is None:
        raise UavTwinError(
            f"{name}: no steady state for N = {problem.n_uavs} from the start batteries it was given ({why}; "
            "try --policy exact, or a larger fleet: 'uav-twin size')"
        )
    return best
