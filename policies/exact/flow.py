"""The exact P3 planner: integer flow through a time-expanded graph, solved by HiGHS.

The UAVs are identical, so a schedule is an integer flow of N units through the nodes
(hour boundary t, level a, battery bin b).  An arc of hour t goes from (a_prev, b) to
(a, b') with the battery moved *exactly* by ``TransitionTable.step`` from the bin's
representative value ``b * bin_wh``; C3.1 (end >= E_min(a)) and a non-empty battery within
the hour are checked on that exact step.  Two roundings of the arrival battery give two models:

* ``floor`` (a restriction): b' = floor(e_end / bin_wh).  The true battery of every UAV
  stays >= its bin's value (the step is monotone in the starting battery), so every plan
  it returns is truly feasible under :func:`twin.evaluate.evaluate`.
* ``ceil`` (a relaxation): b' = ceil(e_end / bin_wh).  Every truly feasible schedule is a
  flow in it, so its optimum (or HiGHS' dual bound) bounds the true optimum from above,
  and its infeasibility *proves* that no feasible schedule exists.

Objective: the evaluator's sum_t [served_t + C (harvest_t - consumption_t)].  Per UAV the
energy term telescopes to C (E_end_of_day - E_initial), so the model values the last
hour's exact arrival battery; users served in hour t come from choosing m_t (binary z_t,m
over the m allowed by C3.2).  The returned plan is always rescored by the evaluator.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import highspy
import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.twin.physics import GROUND, SERVE

_TOL = 1e-7


@dataclass
class FlowModel:
    """The time-expanded graph; arcs are parallel arrays."""

    rounding: str
    bin_wh: float
    n_bins: int
    arc_hour: NDArray[np.int64]
    arc_from: NDArray[np.int64]  # node code level * n_bins + bin at the start of the hour
    arc_to: NDArray[np.int64]  # node code at the end of the hour
    arc_action: NDArray[np.int64]
    arc_end_wh: NDArray[np.float64]  # exact battery at the end of the hour from the representative
    source: int
    floors: dict[int, list[int]] = field(default_factory=dict)  # hour -> allowed m values
    start_hour: int = 0  # the graph covers hours start_hour .. T-1
    uav_source: NDArray[np.int64] | None = None  # [N] each UAV's start node (None: all at `source`)
    initial_wh: NDArray[np.float64] | None = None  # [N] each UAV's battery at start_hour (None: initial_wh)

    def supplies(self, n: int) -> dict[int, int]:
        """Start node -> number of UAVs starting there."""
        if self.uav_source is None:
            return {int(self.source): n}
        codes, counts = np.unique(self.uav_source, return_counts=True)
        return {int(c): int(k) for c, k in zip(codes, counts, strict=True)}

    @property
    def n_arcs(self) -> int:
        return int(self.arc_hour.size)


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


def _round(e: NDArray[np.float64], bin_wh: float, rounding: str, n_bins: int) -> NDArray[np.int64]:
    x = e / bin_wh
    b = np.floor(x + 1e-9) if rounding == "floor" else np.ceil(x - 1e-9)
    return np.clip(b, 0, n_bins - 1).astype(np.int64)


def build_flow(
    problem: P3Problem,
    *,
    bin_wh: float = 2.0,
    rounding: str = "floor",
    start_hour: int = 0,
    initial_wh: Any = None,
    initial_level: Any = None,
) -> FlowModel:
    """Forward-reachable, backward-pruned graph of the day.

    ``start_hour`` / ``initial_wh`` [N] / ``initial_level`` [N]: the rest of a day from a measured
    state (re-planning): one flow source per distinct (level, battery bin) of the UAVs."""
    if rounding not in ("floor", "ceil"):
        raise ValueError("rounding must be 'floor' or 'ceil'")
    tab = problem.table
    T = problem.n_hours
    cap = tab.capacity_wh
    n_bins = int(np.floor(cap / bin_wh + 1e-9)) + 1
    if rounding == "ceil" and (n_bins - 1) * bin_wh < cap - 1e-9:
        n_bins += 1
    N = problem.n_uavs
    uav_source = e_init = None
    if initial_wh is None and initial_level is None and start_hour == 0:
        e0 = float(problem.scenario.battery.initial_wh)
        b0 = int(_round(np.array([e0]), bin_wh, rounding, n_bins)[0])
        source = GROUND * n_bins + b0
        states = np.array([source])
    else:
        if not 0 <= start_hour < T:
            raise ValueError(f"start_hour must be in 0..{T - 1}")
        e_init = (
            np.full(N, float(problem.scenario.battery.initial_wh))
            if initial_wh is None
            else np.minimum(np.asarray(initial_wh, dtype=float), cap)
        )
        lv0 = np.full(N, GROUND) if initial_level is None else np.asarray(initial_level, dtype=np.int64)
        # floor: a UAV's true battery >= its bin's value (a restriction, as for the arcs)
        b_init = _round(np.maximum(e_init, 0.0), bin_wh, "floor", n_bins)
        uav_source = (lv0 * n_bins + b_init).astype(np.int64)
        source = int(uav_source[0])
        states = np.unique(uav_source)
    hours, froms, tos, acts, ends = [], [], [], [], []
    for t in range(start_hour, T):
        lv, b = np.divmod(states, n_bins)
        e = np.minimum(b * bin_wh, cap)
        for a in range(3):
            av = np.full(states.size, a)
            e_end, _, _, low = tab.step(t, lv, av, e)
            ok = (e_end >= tab.e_min_wh[a] - _TOL) & (low >= -_TOL)
            nb = _round(np.maximum(e_end[ok], 0.0), bin_wh, rounding, n_bins)
            hours.append(np.full(ok.sum(), t))
            froms.append(states[ok])
            tos.append(a * n_bins + nb)
            acts.append(av[ok])
            ends.append(e_end[ok])
        states = np.unique(np.concatenate(tos[-3:]))
    arc_hour = np.concatenate(hours)
    arc_from = np.concatenate(froms)
    arc_to = np.concatenate(tos)
    arc_action = np.concatenate(acts)
    arc_end = np.concatenate(ends)
    # backward prune: an arc of hour t < T-1 must end where some arc of hour t+1 starts
    keep = np.ones(arc_hour.size, dtype=bool)
    for t in range(T - 2, start_hour - 1, -1):
        nxt = np.unique(arc_from[keep & (arc_hour == t + 1)])
        cur = arc_hour == t
        keep[cur] = np.isin(arc_to[cur], nxt)
    fm = FlowModel(
        rounding=rounding,
        bin_wh=bin_wh,
        n_bins=n_bins,
        arc_hour=arc_hour[keep],
        arc_from=arc_from[keep],
        arc_to=arc_to[keep],
        arc_action=arc_action[keep],
        arc_end_wh=arc_end[keep],
        source=source,
        start_hour=start_hour,
        uav_source=uav_source,
        initial_wh=e_init,
    )
    fm.floors = {t: ms for t, ms in allowed_serving(problem).items() if t >= start_hour}
    return fm


def allowed_serving(
    problem: P3Problem, relax_hours: set[int] | frozenset[int] = frozenset()
) -> dict[int, list[int]]:
    """Hour -> serving counts m allowed by C3.2 (hours without users are left out: any m, 0 users)."""
    p_min = problem.scenario.service.p_min
    out: dict[int, list[int]] = {}
    for t in range(problem.n_hours):
        if problem.total[t] <= 0 and not problem.served[t].any():
            continue
        ok = problem.served[t] >= p_min * problem.total[t] - 1e-9
        if t in relax_hours:
            ok[:] = True
        out[t] = [int(m) for m in np.nonzero(ok)[0]]
    return out


def _highs_model(
    problem: P3Problem, fm: FlowModel, floors: dict[int, list[int]], objective: bool
) -> tuple[highspy.HighsLp, int]:
    """Columns: arcs (integer 0..N), then z_{t,m} (binary).  Returns (lp, number of arc columns)."""
    N = problem.n_uavs
    T = problem.n_hours
    C = problem.c_energy
    nA = fm.n_arcs
    # node rows: every (t, node) with t in 1..T-1 that arcs touch, plus the source row at t = 0
    key_in = fm.arc_hour + 1  # boundary index of arc_to
    codes_in = key_in * (3 * fm.n_bins) + fm.arc_to
    codes_out = fm.arc_hour * (3 * fm.n_bins) + fm.arc_from
    inner = np.unique(np.concatenate([codes_in[key_in < T], codes_out]))
    row_of = {int(c): i for i, c in enumerate(inner)}
    n_node_rows = inner.size
    rows_i, cols_i, vals = [], [], []
    # arc columns: +1 in its tail row (outflow), -1 in its head row (inflow) if inner
    r_out = np.array([row_of[int(c)] for c in codes_out])
    rows_i.append(r_out)
    cols_i.append(np.arange(nA))
    vals.append(np.ones(nA))
    mask_in = key_in < T
    r_in = np.array([row_of[int(c)] for c in codes_in[mask_in]])
    rows_i.append(r_in)
    cols_i.append(np.arange(nA)[mask_in])
    vals.append(-np.ones(mask_in.sum()))
    row_lo = np.zeros(n_node_rows)
    row_hi = np.zeros(n_node_rows)
    h0 = fm.start_hour
    for code, k in fm.supplies(N).items():
        src = row_of[int(h0 * (3 * fm.n_bins) + code)]
        row_lo[src] = row_hi[src] = k
    # serving rows: sum serve arcs - sum m z = 0 ; sum z = 1
    col_cost = np.zeros(nA)
    if objective:
        last = fm.arc_hour == T - 1
        col_cost[last] = C * fm.arc_end_wh[last]
    z_cost: list[float] = []
    z_rows: list[tuple[int, int, float]] = []
    n_rows = n_node_rows
    extra_lo: list[float] = []
    extra_hi: list[float] = []
    zcol = nA
    for t, ms in sorted(floors.items()):
        r_m, r_one = n_rows, n_rows + 1
        n_rows += 2
        extra_lo += [0.0, 1.0]
        extra_hi += [0.0, 1.0]
        srv = np.nonzero((fm.arc_hour == t) & (fm.arc_action == SERVE))[0]
        rows_i.append(np.full(srv.size, r_m))
        cols_i.append(srv)
        vals.append(np.ones(srv.size))
        for m in ms:
            z_rows.append((r_m, zcol, -float(m)))
            z_rows.append((r_one, zcol, 1.0))
            z_cost.append(float(problem.served[t, m]) if objective else 0.0)
            zcol += 1
    if z_rows:
        zr = np.array(z_rows)
        rows_i.append(zr[:, 0].astype(np.int64))
        cols_i.append(zr[:, 1].astype(np.int64))
        vals.append(zr[:, 2])
    n_cols = zcol
    rows = np.concatenate(rows_i)
    cols = np.concatenate(cols_i)
    v = np.concatenate(vals)
    order = np.lexsort((rows, cols))
    rows, cols, v = rows[order], cols[order], v[order]
    start = np.searchsorted(cols, np.arange(n_cols + 1))
    lp = highspy.HighsLp()
    lp.num_col_ = n_cols
    lp.num_row_ = n_rows
    lp.col_cost_ = np.concatenate([col_cost, np.array(z_cost)])
    lp.col_lower_ = np.zeros(n_cols)
    lp.col_upper_ = np.concatenate([np.full(nA, float(N)), np.ones(n_cols - nA)])
    lp.row_lower_ = np.concatenate([row_lo, np.array(extra_lo)])
    lp.row_upper_ = np.concatenate([row_hi, np.array(extra_hi)])
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = start.astype(np.int32)
    lp.a_matrix_.index_ = rows.astype(np.int32)
    lp.a_matrix_.value_ = v
    lp.integrality_ = [highspy.HighsVarType.kInteger] * n_cols
    lp.sense_ = highspy.ObjSense.kMaximize
    e_start = (
        N * float(problem.scenario.battery.initial_wh)
        if fm.initial_wh is None
        else float(fm.initial_wh.sum())
    )
    lp.offset_ = -C * e_start if objective else 0.0
    return lp, nA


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


def _run(lp: highspy.HighsLp, time_limit: float, threads: int, gap: float) -> highspy.Highs:
    h = _new_highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("time_limit", float(time_limit))
    h.setOptionValue("threads", int(threads))
    h.setOptionValue("mip_rel_gap", float(gap))
    h.setOptionValue("random_seed", 0)
    h.passModel(lp)
    h.run()
    return h


def _decompose(problem: P3Problem, fm: FlowModel, x: NDArray[np.float64]) -> NDArray[np.int64]:
    """Split the integer flow into N UAV paths (any split will do: the UAVs are identical)."""
    T, N = problem.n_hours, problem.n_uavs
    h0 = fm.start_hour
    flow = np.rint(x).astype(np.int64)
    sched = np.zeros((T - h0, N), dtype=np.int64)
    node = np.full(N, fm.source) if fm.uav_source is None else fm.uav_source.copy()
    for t in range(h0, T):
        idx = np.nonzero((fm.arc_hour == t) & (flow > 0))[0]
        left = dict(zip(idx.tolist(), flow[idx].tolist(), strict=True))
        by_from: dict[int, list[int]] = {}
        for a in idx.tolist():
            by_from.setdefault(int(fm.arc_from[a]), []).append(a)
        for i in range(N):
            for a in by_from.get(int(node[i]), []):
                if left[a] > 0:
                    left[a] -= 1
                    sched[t - h0, i] = fm.arc_action[a]
                    node[i] = fm.arc_to[a]
                    break
            else:  # pragma: no cover - conservation makes this unreachable
                raise RuntimeError("flow decomposition failed")
    return sched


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
    problem: P3Problem, fm: FlowModel, floors: dict[int, list[int]], time_limit: float, threads: int
) -> bool | None:
    lp, _ = _highs_model(problem, fm, floors, objective=False)
    h = _run(lp, time_limit, threads, 1.0)
    st = _status(h)
    if st == "infeasible":
        return False
    return True if _has_solution(h) else None


def infeasible_hours(
    problem: P3Problem,
    *,
    bin_wh: float = 2.0,
    time_limit: float = 60.0,
    threads: int = 1,
    fm: FlowModel | None = None,
) -> list[int] | None:
    """A minimal set of hours whose service floors (C3.2) cannot all be met (proven on the relaxation).

    Deletion filter on the ``ceil`` relaxation: drop each hour's floor in turn and keep it dropped
    if the rest stays infeasible.  Returns ``[]`` if the relaxation is feasible (no proof), ``None``
    if a check ran out of time.  Dropping any one returned hour makes the rest satisfiable (on the
    relaxation); with none of them dropped no schedule exists at all.
    """
    fm = fm or build_flow(problem, bin_wh=bin_wh, rounding="ceil")
    floors_all = allowed_serving(problem)
    hard = [t for t in floors_all if problem.min_serving[t] > 0 or problem.min_serving[t] < 0]
    first = _feasible(problem, fm, floors_all, time_limit, threads)
    if first is None:
        return None
    if first:
        return []
    keep = list(hard)
    for t in list(hard):
        trial = [h for h in keep if h != t]
        relax = set(floors_all) - set(trial)
        res = _feasible(problem, fm, allowed_serving(problem, relax), time_limit, threads)
        if res is None:
            return None
        if not res:
            keep = trial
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
) -> ExactResult:
    """Optimal (or best, with proven gap) feasible schedule, scored by the evaluator.

    ``bound``: also solve the ``ceil`` relaxation for a proven upper bound on the true optimum.
    ``explain``: when no feasible plan exists, name the hours whose floors cannot all be met.
    ``start_hour`` / ``initial_wh`` [N] / ``initial_level`` [N]: plan only hours start_hour .. T-1
    from that measured state (re-planning mid-day); the schedule is then [T - start_hour, N], scored by
    the evaluator from that state, and no bound or explanation is computed (``bound``/``explain``
    ignored).
    """
    t0 = time.perf_counter()
    tail = start_hour > 0 or initial_wh is not None or initial_level is not None
    fm = build_flow(
        problem,
        bin_wh=bin_wh,
        rounding="floor",
        start_hour=start_hour,
        initial_wh=initial_wh,
        initial_level=initial_level,
    )
    if tail:
        return _solve_tail(problem, fm, time_limit, threads, mip_rel_gap, initial_wh, initial_level, t0)
    lp, nA = _highs_model(problem, fm, fm.floors, objective=True)
    h = _run(lp, time_limit, threads, mip_rel_gap)
    st = _status(h)
    info: dict[str, Any] = {"bin_wh": bin_wh, "floor_arcs": fm.n_arcs, "floor_status": st}
    sched = None
    obj = model_obj = None
    if _has_solution(h):
        x = np.asarray(h.getSolution().col_value)[:nA]
        sched = _decompose(problem, fm, x)
        ev = problem.evaluate(sched)
        obj = ev.objective
        model_obj = float(h.getInfo().objective_function_value)
        info["floor_dual_bound"] = float(h.getInfo().mip_dual_bound)
        info["feasible_by_evaluator"] = ev.feasible
    ub = None
    infeasible: list[int] = []
    message = ""
    if bound or sched is None:
        left = max(1.0, time_limit - (time.perf_counter() - t0))
        fc = build_flow(problem, bin_wh=bin_wh, rounding="ceil")
        lpc, _ = _highs_model(problem, fc, fc.floors, objective=True)
        hc = _run(lpc, left, threads, mip_rel_gap)
        stc = _status(hc)
        info["ceil_status"] = stc
        info["ceil_arcs"] = fc.n_arcs
        if stc == "infeasible":
            st = "infeasible"
            if explain:
                hrs = infeasible_hours(problem, fm=fc, time_limit=max(5.0, left), threads=threads)
                infeasible = hrs or []
                if hrs:
                    message = (
                        f"no feasible schedule for N = {problem.n_uavs}: the service floors of hours "
                        f"{', '.join(map(str, hrs))} cannot all be met (proven on the relaxation)"
                    )
            if not message:
                message = f"no feasible schedule for N = {problem.n_uavs} (proven on the relaxation)"
        elif _has_solution(hc) or stc == "optimal":
            ub = float(
                hc.getInfo().mip_dual_bound if stc != "optimal" else hc.getInfo().objective_function_value
            )
            ub = max(ub, float(hc.getInfo().mip_dual_bound)) if stc != "optimal" else ub
            if sched is None:
                st = "inconclusive"
                message = (
                    f"no plan found at {bin_wh} Wh bins but the relaxation is feasible: try a smaller bin"
                )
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
    )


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
    from uav_twin.twin.evaluate import evaluate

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
