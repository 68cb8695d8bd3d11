"""Fleet sizing: the smallest fleet that flies one day from full batteries, and the smallest that
runs indefinitely (a steady-state day, :mod:`policies.exact.periodic`).

Each fleet size N is decided, cheapest first: a greedy plan that flies (for the steady state:
greedy's fixed point, :mod:`policies.common.steady`) decides at once; else the exact planner's two
models at a battery bin b, coarse first: the ``ceil`` relaxation infeasible at any b *proves* that
no schedule exists for N (and the deletion filter names the hours whose service floors cannot all
be met); the ``floor`` restriction feasible at any b is a plan that flies.  Where neither decides
at b, b is halved (down to the last of ``bins``); a size still undecided is reported as such.
Feasibility is monotone in N (a UAV more may stay on the ground), so the search gallops up from
the largest hourly serving floor and then bisects.  For each N decided feasible the objective is
the evaluator's, of the better of greedy's plan and the exact planner's best in ``objective_s``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from uav_twin.policies.common.problem import P3Problem, make_problem
from uav_twin.policies.exact.flow import build_flow
from uav_twin.policies.exact.solve import feasible_schedule, infeasible_hours, solve_exact
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.mapping import ServiceMap
from uav_twin.twin.model.scenario import Scenario

BINS_WH = (10.0, 5.0, 2.0)  # battery bins tried in turn, Wh
OBJECTIVE_BIN_WH = 5.0  # the exact planner's bin for the objective of a size greedy decided


@dataclass(frozen=True)
class SizeRow:
    """One fleet size tried for one question (one day from full batteries, or steady state)."""

    n_uavs: int
    periodic: bool
    feasible: bool | None  # None: undecided at the finest bin
    bin_wh: float  # the bin that decided it (0: greedy's plan flies)
    objective: float | None = None  # the best plan's objective (feasible sizes)
    infeasible_hours: list[int] = field(default_factory=list)  # the proof's hours (the size below the answer)
    time_s: float = 0.0


@dataclass(frozen=True)
class Sizing:
    one_day: int | None  # None: not within max_uavs
    perpetual: int | None
    rows: list[SizeRow]

    def to_dict(self) -> dict[str, Any]:
        return {"one_day": self.one_day, "perpetual": self.perpetual, "rows": [asdict(r) for r in self.rows]}


def _heuristic(prob: P3Problem, periodic: bool) -> float | None:
    """The greedy plan's objective where it flies (periodic: its steady state), else None."""
    from uav_twin.policies.greedy import greedy_schedule

    return _flown_objective(prob, greedy_schedule, None, periodic)


def _flown_objective(prob: P3Problem, plan_day: Any, start: Any, periodic: bool) -> float | None:
    """The evaluator's objective of the day ``plan_day(problem)`` [T, N] where it flies, else None.
    ``periodic``: flown again and again from where it ends, from ``start`` (default the problem's),
    it must reach a day whose end dominates its start; that day is scored."""
    from uav_twin.policies.common.steady import steady_state_day

    p = prob if start is None else prob.starting_from(start)
    if not periodic:
        ev = p.evaluate(plan_day(p))
        return float(ev.objective) if ev.feasible else None
    try:
        day = steady_state_day(p, plan_day, max_days=30)
    except UavTwinError:
        return None
    return float(p.starting_from(day.start_wh).evaluate(day.schedule).objective)


def _decide(
    prob: P3Problem, periodic: bool, bins: tuple[float, ...], time_limit: float
) -> tuple[bool | None, float | None, float | None]:
    """(feasible, the bin that decided it (None: greedy's plan flies), the deciding plan's objective)."""
    greedy = _heuristic(prob, periodic)
    if greedy is not None:
        return True, None, greedy
    for b in bins:
        ceil = build_flow(prob, bin_wh=b, rounding="ceil", periodic=periodic)
        ok, sched, start = feasible_schedule(prob, ceil, ceil.floors, time_limit)
        if ok is False:
            return False, b, None
        found = None if sched is None else _flown_objective(prob, lambda _p, d=sched: d, start, periodic)
        if found is not None:  # the relaxation's day flies as it is
            return True, b, found
        floor = build_flow(prob, bin_wh=b, rounding="floor", periodic=periodic)
        ok, sched, start = feasible_schedule(prob, floor, floor.floors, time_limit)
        if ok:
            return True, b, _flown_objective(prob, lambda _p, d=sched: d, start, periodic)
    return None, bins[-1], None


def check_size(
    scenario: Scenario,
    mapping: ServiceMap,
    n: int,
    periodic: bool,
    *,
    bins: tuple[float, ...] = BINS_WH,
    time_limit: float = 60.0,
    objective_s: float = 5.0,
    objective: bool = True,
    explain: bool = False,
) -> SizeRow:
    """Decide whether ``n`` UAVs can fly the day (``periodic``: forever); see the module doc."""
    t0 = time.perf_counter()
    prob = make_problem(scenario.override(**{"fleet.n_uavs": n}), mapping)
    ok, b, obj = _decide(prob, periodic, bins, time_limit)
    hours: list[int] = []
    if ok and objective:  # the better of the deciding plan and the exact planner's in objective_s
        obj = _better(prob, periodic, b or OBJECTIVE_BIN_WH, objective_s, obj)
    elif ok is False and explain:
        fm = build_flow(prob, bin_wh=b, rounding="ceil", periodic=periodic)
        hours = infeasible_hours(prob, fm=fm) or []
    return SizeRow(n, periodic, ok, b or 0.0, obj, hours, time.perf_counter() - t0)


def _better(
    prob: P3Problem, periodic: bool, bin_wh: float, objective_s: float, known: float | None
) -> float | None:
    """The better of ``known`` and the exact planner's objective in ``objective_s`` seconds."""
    res = solve_exact(
        prob, bin_wh=bin_wh, periodic=periodic, time_limit=objective_s, bound=False, explain=False
    )
    found = [v for v in (res.objective, known) if v is not None]
    return max(found) if found else None


def best_objective(
    scenario: Scenario, mapping: ServiceMap, row: SizeRow, objective_s: float = 5.0
) -> float | None:
    """The objective of a feasible ``row``: its deciding plan's, or the exact planner's if better."""
    prob = make_problem(scenario.override(**{"fleet.n_uavs": row.n_uavs}), mapping)
    return _better(prob, row.periodic, row.bin_wh or OBJECTIVE_BIN_WH, objective_s, row.objective)


def smallest_fleet(
    scenario: Scenario,
    mapping: ServiceMap,
    periodic: bool,
    *,
    start: int | None = None,
    max_uavs: int = 64,
    progress: Callable[[SizeRow], None] | None = None,
    objectives: bool = True,
    explain: bool = True,
    **kw: Any,
) -> tuple[int | None, list[SizeRow]]:
    """(the smallest N in ``start`` .. ``max_uavs`` that is feasible or None, every row tried).

    ``objectives``: the objective of every feasible size tried; ``explain``: name the failing hours
    of the size below the answer."""
    base = make_problem(scenario.override(**{"fleet.n_uavs": max(1, mapping.max_uavs)}), mapping)
    if (base.min_serving < 0).any():
        t = int((base.min_serving < 0).argmax())
        raise UavTwinError(
            f"hour {t}: even {mapping.max_uavs} serving UAVs miss the service floor p_min = "
            f"{scenario.service.p_min:g} (lower service.p_min or make a mapping for more UAVs)"
        )
    lo = max(1, int(base.min_serving.max()), start or 1)  # every size below lo fails an hour's floor
    rows: dict[int, SizeRow] = {}

    def row(n: int) -> SizeRow:
        if n not in rows:
            rows[n] = check_size(scenario, mapping, n, periodic, objective=objectives, **kw)
            if progress is not None:
                progress(rows[n])
        return rows[n]

    step, hi, known_bad = 1, lo, lo - 1
    while row(hi).feasible is not True:  # gallop
        known_bad = hi if row(hi).feasible is False else known_bad
        if hi >= max_uavs:
            return None, sorted(rows.values(), key=lambda r: r.n_uavs)
        hi, step = min(max_uavs, hi + step), step * 2
    a, b = known_bad, hi  # a fails (or is below lo), b flies
    while b - a > 1:
        mid = (a + b) // 2
        if row(mid).feasible is True:
            b = mid
        else:
            a = mid
    if explain and a >= 1 and (a not in rows or rows[a].feasible is False):  # the proof, named
        rows[a] = check_size(scenario, mapping, a, periodic, objective=objectives, explain=True, **kw)
        if progress is not None:
            progress(rows[a])
    return b, sorted(rows.values(), key=lambda r: r.n_uavs)


def size_fleet(
    scenario: Scenario, mapping: ServiceMap, *, progress: Callable[[SizeRow], None] | None = None, **kw: Any
) -> Sizing:
    """Both answers: one day from full batteries, then the steady state (never smaller)."""
    one, rows1 = smallest_fleet(scenario, mapping, False, progress=progress, **kw)
    if one is None:
        return Sizing(None, None, rows1)
    per, rows2 = smallest_fleet(scenario, mapping, True, start=one, progress=progress, **kw)
    return Sizing(one, per, rows1 + rows2)
