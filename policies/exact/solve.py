"""Solving the exact P3 planner's flow (:mod:`policies.exact.flow`) with HiGHS.

Two roundings of the arrival battery give two models: ``floor`` (a restriction: every plan it
returns is truly feasible under :func:`twin.model.evaluate.evaluate`) and ``ceil`` (a relaxation: its
optimum or dual bound bounds the true optimum, and its infeasibility proves that no feasible
schedule exists).  A steady-state day (``periodic=True``, :mod:`policies.exact.periodic`) is
solved the same way, its start batteries chosen by the solver.
"""

from __future__ import annotations

import concurrent.futures
import functools
import time
from dataclasses import dataclass, field, replace
from typing import Any

import highspy
import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.exact.flow import FlowModel, _decompose, _highs_model, allowed_serving, build_flow
from uav_twin.policies.exact.periodic import start_bins
from uav_twin.twin.model.evaluate import steady_state_problems
from uav_twin.twin.model.physics import GROUND

#: branch-and-bound nodes each check naming the failing hours may take (the relaxation's checks
#: settle at the root node on the shipped scenarios; a work limit gives the same answer on any host)
EXPLAIN_NODES = 2000


@dataclass
class ExactResult:
    schedule: NDArray[np.int64] | None
    status: str  # optimal | time_limit | infeasible | inconclusive
    objective: float | None  # the evaluator's objective of the returned schedule
    model_objective: float | None
    bound: float | None  # proven upper bound on the true optimum (ceil relaxation)
    gap: float | None  # (bound - objective) / |bound|
    time_s: float
    n_arcs: int
    infeasible_hours: list[int] = field(default_factory=list)
    message: str = ""
    info: dict[str, Any] = field(default_factory=dict)
    start_wh: NDArray[np.float64] | None = None  # [N] periodic: the start batteries chosen, Wh


_BANNER_DONE = False


def _new_highs() -> highspy.Highs:
    """A silent HiGHS instance (its one-off licence banner goes to /dev/null, not our stdout)."""
    global _BANNER_DONE
    if _BANNER_DONE:
        return highspy.Highs()
    import os
    import sys

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            h = highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    _BANNER_DONE = True
    return h


def _run(
    lp: highspy.HighsLp, time_limit: float, threads: int, gap: float, max_nodes: int | None = None
) -> highspy.Highs:
    h = _new_highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("time_limit", float(time_limit))
    if max_nodes is not None:  # a limit of work, not of wall time: the same answer on a busy host
        h.setOptionValue("mip_max_nodes", int(max_nodes))
    h.setOptionValue("threads", int(threads))
    h.setOptionValue("mip_rel_gap", float(gap))
    h.setOptionValue("random_seed", 0)
    h.passModel(lp)
    h.run()
    return h


def _status(h: highspy.Highs) -> str:
    st = h.getModelStatus()
    if st == highspy.HighsModelStatus.kOptimal:
        return "optimal"
    if st == highspy.HighsModelStatus.kInfeasible:
        return "infeasible"
    if st in (highspy.HighsModelStatus.kTimeLimit, highspy.HighsModelStatus.kInterrupt):
        return "time_limit"
    return h.modelStatusToString(st)


def _has_solution(h: highspy.Highs) -> bool:
    return h.getInfo().primal_solution_status == 2  # kSolutionStatusFeasible


def _feasible(
    problem: P3Problem,
    fm: FlowModel,
    floors: dict[int, list[int]],
    time_limit: float,
    threads: int,
    max_nodes: int | None = None,
) -> bool | None:
    return feasible_schedule(problem, fm, floors, time_limit, threads, max_nodes)[0]


def feasible_schedule(
    problem: P3Problem,
    fm: FlowModel,
    floors: dict[int, list[int]],
    time_limit: float,
    threads: int = 1,
    max_nodes: int | None = None,
) -> tuple[bool | None, NDArray[np.int64] | None, NDArray[np.float64] | None]:
    """(feasible in the model or None if undecided within ``time_limit`` s or ``max_nodes``
    branch-and-bound nodes, a schedule of the model, its start batteries)."""
    lp, nA = _highs_model(problem, fm, floors, objective=False)
    h = _run(lp, time_limit, threads, 1.0, max_nodes)
    if _status(h) == "infeasible":
        return False, None, None
    if not _has_solution(h):
        return None, None, None
    x = np.asarray(h.getSolution().col_value)
    if not fm.periodic:
        return True, _decompose(problem, fm, x[:nA]), None
    return (True, *_periodic_day(problem, fm, x, nA))


def _periodic_day(
    problem: P3Problem, fm: FlowModel, x: NDArray[np.float64], n_arcs: int
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """(schedule [T, N], start batteries [N] Wh) of a periodic model's solution ``x`` (all columns)."""
    bins = start_bins(fm, x)
    sched = _decompose(problem, replace(fm, uav_source=GROUND * fm.n_bins + bins), x[:n_arcs])
    return sched, np.minimum(bins * fm.bin_wh, problem.table.capacity_wh)


def infeasible_hours(
    problem: P3Problem,
    *,
    bin_wh: float = 2.0,
    time_limit: float = 600.0,
    threads: int = 1,
    fm: FlowModel | None = None,
    max_nodes: int | None = EXPLAIN_NODES,
) -> list[int] | None:
    """A minimal set of hours whose service floors (C3.2) cannot all be met (proven on the relaxation).

    Deletion filter on the ``ceil`` relaxation: drop each hour's floor in turn and keep it dropped
    if the rest stays infeasible.  Returns ``[]`` if the relaxation is feasible (no proof), ``None``
    if a check was undecided within ``max_nodes`` branch-and-bound nodes (a limit of work, so the
    answer does not depend on how busy the host is; ``time_limit`` s is a backstop).  Dropping any
    one returned hour makes the rest satisfiable (on the relaxation); with none of them dropped no
    schedule exists at all.
    """
    fm = fm or build_flow(problem, bin_wh=bin_wh, rounding="ceil")
    floors_all = allowed_serving(problem)
    hard = [t for t in floors_all if problem.min_serving[t] > 0 or problem.min_serving[t] < 0]
    first = _feasible(problem, fm, floors_all, time_limit, threads, max_nodes)
    if first is None:
        return None
    if first:
        return []

    def feasible_without(floors: list[int]) -> bool | None:
        relax = set(floors_all) - set(floors)
        return _feasible(problem, fm, allowed_serving(problem, relax), time_limit, threads, max_nodes)

    keep, i = list(hard), 0
    with concurrent.futures.ThreadPoolExecutor(2, thread_name_prefix="exact-explain") as pool:
        while i < len(hard):
            t, nxt = hard[i], hard[i + 1] if i + 1 < len(hard) else None
            now = pool.submit(feasible_without, [h for h in keep if h != t])
            # the next hour's check, speculated with t kept: a feasible answer holds either way (with
            # t dropped there are fewer floors), an infeasible one only if t is kept
            ahead = None if nxt is None else pool.submit(feasible_without, [h for h in keep if h != nxt])
            res = now.result()
            if res is None:
                return None
            if not res:
                keep.remove(t)
            nres = None if ahead is None else ahead.result()
            if ahead is None or not (nres or res):  # the last hour, or t dropped and nxt not known feasible
                i += 1  # (nxt is checked again without t)
            elif nres is None:  # t kept: the speculation was nxt's own check, and it ran out of time
                return None
            else:  # nxt decided: kept if feasible, dropped (t kept) if not
                if not nres:
                    keep.remove(nxt)
                i += 2
    return keep


def solve_exact(
    problem: P3Problem,
    *,
    bin_wh: float = 2.0,
    time_limit: float = 120.0,
    threads: int = 1,
    mip_rel_gap: float = 1e-6,
    bound: bool = True,
    explain: bool = True,
    start_hour: int = 0,
    initial_wh: Any = None,
    initial_level: Any = None,
    periodic: bool = False,
    end_target_wh: Any = None,
    concurrent_bound: bool = True,
) -> ExactResult:
    """Optimal (or best, with proven gap) feasible schedule, scored by the evaluator.

    ``bound``: also solve the ``ceil`` relaxation for a proven upper bound on the true optimum
    (``concurrent_bound``: in a thread beside the plan's model, so on two cores at once; HiGHS
    releases the GIL).
    ``explain``: when no feasible plan exists, name the hours whose floors cannot all be met.
    ``start_hour`` / ``initial_wh`` [N] / ``initial_level`` [N] (or the problem's ``start_wh``): plan
    only hours start_hour .. T-1 from that measured state (re-planning mid-day); the schedule is
    then [T - start_hour, N], scored by the evaluator from that state, and no bound or
    explanation is computed (``bound``/``explain`` ignored).
    ``periodic``: a steady-state day; the start batteries are chosen (``start_wh`` of the result)
    and the day ends on the ground with batteries dominating them.
    ``end_target_wh`` [N]: the day ends on the ground with batteries dominating these (the next
    day's steady-state start, :mod:`policies.multiday`).
    """
    t0 = time.perf_counter()
    tail = not periodic and (
        start_hour > 0 or initial_wh is not None or initial_level is not None or problem.start_wh is not None
    )
    fm = build_flow(
        problem,
        bin_wh=bin_wh,
        rounding="floor",
        start_hour=start_hour,
        initial_wh=initial_wh,
        initial_level=initial_level,
        periodic=periodic,
        end_target_wh=end_target_wh,
    )
    if tail:
        return _solve_tail(problem, fm, time_limit, threads, mip_rel_gap, initial_wh, initial_level, t0)
    info: dict[str, Any] = {"bin_wh": bin_wh, "floor_arcs": fm.n_arcs, "periodic": periodic}
    relax = functools.partial(
        _relaxation, problem, bin_wh, threads=threads, mip_rel_gap=mip_rel_gap, periodic=periodic,
        explain=explain, info=info, end_target_wh=end_target_wh,
    )  # fmt: skip
    beside = None
    if bound and concurrent_bound:  # the bound's relaxation on a second core, beside the plan's model
        pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="exact-bound")
        beside = pool.submit(relax, time_limit)
        pool.shutdown(wait=False)  # the submitted solve runs on; result() waits for it
    lp, nA = _highs_model(problem, fm, fm.floors, objective=True)
    h = _run(lp, time_limit, threads, mip_rel_gap)
    st = _status(h)
    info["floor_status"] = st
    sched = start = None
    obj = model_obj = None
    if _has_solution(h):
        x = np.asarray(h.getSolution().col_value)
        if periodic:
            sched, start = _periodic_day(problem, fm, x, nA)
            ev = problem.starting_from(start).evaluate(sched)
            info["steady_state_problems"] = steady_state_problems(start, ev.battery_end_wh[-1], sched[-1])
        else:
            sched = _decompose(problem, fm, x[:nA])
            ev = problem.evaluate(sched)
        obj = ev.objective
        model_obj = float(h.getInfo().objective_function_value)
        info["floor_dual_bound"] = float(h.getInfo().mip_dual_bound)
        info["feasible_by_evaluator"] = ev.feasible
    ub, infeasible, message = None, [], ""
    if bound or sched is None:
        if beside is not None:
            ub, proven, infeasible, message = beside.result()
        else:
            ub, proven, infeasible, message = relax(max(1.0, time_limit - (time.perf_counter() - t0)))
        if proven:
            st = "infeasible"
        elif sched is None and ub is not None:
            st = "inconclusive"
            message = f"no plan found at {bin_wh} Wh bins but the relaxation is feasible: try a smaller bin"
    gap = None
    if obj is not None and ub is not None:
        gap = max(0.0, (ub - obj) / max(abs(ub), 1e-9))
    if sched is not None and st == "optimal" and gap is not None and gap > 1e-6:
        st = "optimal_on_grid"
    return ExactResult(
        schedule=sched,
        status=st,
        objective=obj,
        model_objective=model_obj,
        bound=ub,
        gap=gap,
        time_s=time.perf_counter() - t0,
        n_arcs=fm.n_arcs,
        infeasible_hours=infeasible,
        message=message,
        info=info,
        start_wh=start,
    )


def _relaxation(
    problem: P3Problem,
    bin_wh: float,
    time_limit: float,
    *,
    threads: int,
    mip_rel_gap: float,
    periodic: bool,
    explain: bool,
    info: dict[str, Any],
    end_target_wh: Any = None,
) -> tuple[float | None, bool, list[int], str]:
    """Solve the ``ceil`` relaxation: (upper bound or None, infeasibility proven, the hours whose
    floors cannot all be met, message)."""
    fc = build_flow(problem, bin_wh=bin_wh, rounding="ceil", periodic=periodic, end_target_wh=end_target_wh)
    lpc, _ = _highs_model(problem, fc, fc.floors, objective=True)
    hc = _run(lpc, time_limit, threads, mip_rel_gap)
    stc = _status(hc)
    info["ceil_status"] = stc
    info["ceil_arcs"] = fc.n_arcs
    what = "steady-state schedule" if periodic else "feasible schedule"
    if stc == "infeasible":
        hrs = infeasible_hours(problem, fm=fc, threads=threads) if explain else []
        hrs = hrs or []
        message = f"no {what} for N = {problem.n_uavs} (proven on the relaxation)"
        if hrs:
            message = (
                f"no {what} for N = {problem.n_uavs}: the service floors of hours "
                f"{', '.join(map(str, hrs))} cannot all be met (proven on the relaxation)"
            )
        return None, True, hrs, message
    if stc == "optimal":
        return float(hc.getInfo().objective_function_value), False, [], ""
    if _has_solution(hc):
        return float(hc.getInfo().mip_dual_bound), False, [], ""
    return None, False, [], ""


def _solve_tail(
    problem: P3Problem,
    fm: FlowModel,
    time_limit: float,
    threads: int,
    mip_rel_gap: float,
    initial_wh: Any,
    initial_level: Any,
    t0: float,
) -> ExactResult:
    """solve_exact for the rest of a day from a measured state (no bound: the start is binned down)."""
    from uav_twin.twin.model.evaluate import evaluate

    N = problem.n_uavs
    info: dict[str, Any] = {"bin_wh": fm.bin_wh, "floor_arcs": fm.n_arcs, "start_hour": fm.start_hour}
    sched = obj = model_obj = None
    try:
        lp, nA = _highs_model(problem, fm, fm.floors, objective=True)
    except KeyError:  # a UAV's start node has no feasible way on: pruned away
        st = "infeasible"
    else:
        h = _run(lp, time_limit, threads, mip_rel_gap)
        st = _status(h)
        if _has_solution(h):
            x = np.asarray(h.getSolution().col_value)[:nA]
            sched = _decompose(problem, fm, x)
            e0 = fm.initial_wh
            lv0 = np.full(N, GROUND) if initial_level is None else np.asarray(initial_level, dtype=np.int64)
            ev = evaluate(
                problem.scenario,
                sched,
                problem.served,
                problem.total,
                table=problem.table,
                start_hour=fm.start_hour,
                initial_wh=e0,
                initial_level=lv0,
            )
            obj = ev.objective
            model_obj = float(h.getInfo().objective_function_value)
            info["feasible_by_evaluator"] = ev.feasible
    info["floor_status"] = st
    return ExactResult(
        schedule=sched,
        status=st,
        objective=obj,
        model_objective=model_obj,
        bound=None,
        gap=None,
        time_s=time.perf_counter() - t0,
        n_arcs=fm.n_arcs,
        message="" if sched is not None else f"no feasible schedule from hour {fm.start_hour} ({st})",
        info=info,
    )
