"""The exact P3 planner's model: integer flow through a time-expanded graph (solved in
:mod:`policies.exact.solve` by HiGHS).

The UAVs are identical, so a schedule is an integer flow of N units through the nodes
(hour boundary t, level a, battery bin b).  An arc of hour t goes from (a_prev, b) to
(a, b') with the battery moved *exactly* by ``TransitionTable.step`` from the bin's
representative value ``b * bin_wh``; C3.1 (end >= E_min(a)) and a non-empty battery within
the hour are checked on that exact step.  Two roundings of the arrival battery give two models:

* ``floor`` (a restriction): b' = floor(e_end / bin_wh).  The true battery of every UAV
  stays >= its bin's value (the step is monotone in the starting battery), so every plan
  it returns is truly feasible under :func:`twin.model.evaluate.evaluate`.
* ``ceil`` (a relaxation): b' = ceil(e_end / bin_wh).  Every truly feasible schedule is a
  flow in it, so its optimum (or HiGHS' dual bound) bounds the true optimum from above,
  and its infeasibility *proves* that no feasible schedule exists.

Objective: the evaluator's sum_t [served_t + C (harvest_t - consumption_t)].  Per UAV the
energy term telescopes to C (E_end_of_day - E_initial), so the model values the last
hour's exact arrival battery; users served in hour t come from choosing m_t (binary z_t,m
over the m allowed by C3.2).  The returned plan is always rescored by the evaluator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import highspy
import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.twin.model.physics import GROUND, SERVE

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
    periodic: bool = False  # start batteries chosen by the solver, the day ends on the ground dominating them
    #: [n_bins] UAVs per bin the day's end must dominate, on the ground (None: no target)
    end_target: NDArray[np.int64] | None = None

    def supplies(self, n: int) -> dict[int, int]:
        """Start node -> number of UAVs starting there."""
        if self.uav_source is None:
            return {int(self.source): n}
        codes, counts = np.unique(self.uav_source, return_counts=True)
        return {int(c): int(k) for c, k in zip(codes, counts, strict=True)}

    @property
    def n_arcs(self) -> int:
        return int(self.arc_hour.size)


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
    periodic: bool = False,
    end_target_wh: Any = None,
) -> FlowModel:
    """Forward-reachable, backward-pruned graph of the day.

    ``start_hour`` / ``initial_wh`` [N] / ``initial_level`` [N]: the rest of a day from a measured
    state (re-planning): one flow source per distinct (level, battery bin) of the UAVs.
    ``periodic``: every battery bin on the ground is a start node (the solver picks the start
    batteries, :mod:`policies.exact.periodic`) and the last hour's arcs all land.
    ``end_target_wh`` [N]: the day ends on the ground with batteries dominating these (tomorrow's
    steady-state start, for a chain of days)."""
    if rounding not in ("floor", "ceil"):
        raise ValueError("rounding must be 'floor' or 'ceil'")
    if periodic and (start_hour or initial_wh is not None or initial_level is not None):
        raise ValueError("periodic: a whole day, its start batteries chosen by the solver")
    if initial_wh is None and problem.start_wh is not None and not periodic:
        initial_wh = problem.start_wh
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
        states = GROUND * n_bins + np.arange(n_bins) if periodic else np.array([source])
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
    land = periodic or end_target_wh is not None
    for t in range(start_hour, T):
        lv, b = np.divmod(states, n_bins)
        e = np.minimum(b * bin_wh, cap)
        for a in (GROUND,) if land and t == T - 1 else range(3):
            av = np.full(states.size, a)
            e_end, _, _, low = tab.step(t, lv, av, e)
            ok = (e_end >= tab.e_min_wh[a] - _TOL) & (low >= -_TOL)
            nb = _round(np.maximum(e_end[ok], 0.0), bin_wh, rounding, n_bins)
            hours.append(np.full(ok.sum(), t))
            froms.append(states[ok])
            tos.append(a * n_bins + nb)
            acts.append(av[ok])
            ends.append(e_end[ok])
        states = np.unique(np.concatenate(tos[-3:])) if t < T - 1 else states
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
        periodic=periodic,
    )
    fm.floors = {t: ms for t, ms in allowed_serving(problem).items() if t >= start_hour}
    if end_target_wh is not None:
        from uav_twin.policies.exact.periodic import target_bins

        fm.end_target = target_bins(fm, end_target_wh, N)
    return fm


def allowed_serving(
    problem: P3Problem, relax_hours: set[int] | frozenset[int] = frozenset()
) -> dict[int, list[int]]:
    """Hour -> serving counts m allowed by C3.2 (hours without users are left out: any m, 0 users)."""
    p_min = problem.scenario.service.p_min
    out: dict[int, list[int]] = {}
    for t in range(problem.n_hours):
        if problem.total[t] <= 0 and not problem.served[t].any() and problem.serving_cap >= problem.n_uavs:
            continue
        ok = problem.served[t] >= p_min * problem.total[t] - 1e-9
        if t in relax_hours:
            ok[:] = True
        ok[problem.serving_cap + 1 :] = False  # the mapping places no more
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
    for code, k in {} if fm.periodic else fm.supplies(N).items():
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
    col_lo: list[float] = []
    col_hi: list[float] = []
    if fm.periodic or fm.end_target is not None:
        from uav_twin.policies.exact.periodic import periodic_block

        pb = periodic_block(fm, N, C if objective else 0.0, row_of, n_rows, zcol)
        rows_i += pb.rows
        cols_i += pb.cols
        vals += pb.vals
        extra_lo += pb.row_lo
        extra_hi += pb.row_hi
        z_cost += pb.cost
        col_lo, col_hi = pb.col_lo, pb.col_hi
        n_rows += len(pb.row_lo)
        zcol += len(pb.cost)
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
    lp.col_lower_ = np.concatenate([np.zeros(n_cols - len(col_lo)), np.array(col_lo, dtype=float)])
    lp.col_upper_ = np.concatenate(
        [np.full(nA, float(N)), np.ones(n_cols - nA - len(col_hi)), np.array(col_hi, dtype=float)]
    )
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
    # periodic: the start batteries are columns, their cost is in the periodic block
    lp.offset_ = -C * e_start if objective and not fm.periodic else 0.0
    return lp, nA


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
