"""Steady-state days for the exact planner: the start batteries become variables of the flow.

A *periodic* (steady-state) day starts with every UAV on the ground at a battery the solver
chooses and ends with every UAV on the ground at least as full, in the sense that can be flown
again tomorrow by identical UAVs: for every level k, at least as many UAVs end at or above k as
started at or above k (the sorted end batteries dominate the sorted start batteries).

In the time-expanded graph (:func:`policies.exact.flow.build_flow` with ``periodic=True``) this
is a circulation.  Columns ``s_b`` (UAVs starting in ground bin b) feed the hour-0 nodes; the
last hour's arcs all land, into end nodes E_b; a *downgrade* column ``d_b`` carries a UAV from E_b
to E_{b-1} (a battery fuller than needed can take any emptier start), and E_b returns ``s_b``
UAVs to the start.  The flow through E_b is therefore a monotone matching of end to start
batteries, so an integer solution is a day that repeats.  The objective's energy term becomes
C (sum of exact end batteries - sum of start bins), as in the evaluator.

With ``floor`` rounding a UAV's true battery stays at or above its bin, so the true end
batteries dominate the start ones; with ``ceil`` rounding every truly periodic day is a flow
(start bins rounded up), so its infeasibility proves that no steady state exists.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.exact.flow import FlowModel
from uav_twin.twin.model.physics import GROUND


@dataclass
class PeriodicBlock:
    """Extra LP columns and rows (appended after the flow's own)."""

    rows: list[NDArray[np.int64]] = field(default_factory=list)
    cols: list[NDArray[np.int64]] = field(default_factory=list)
    vals: list[NDArray[np.float64]] = field(default_factory=list)
    row_lo: list[float] = field(default_factory=list)
    row_hi: list[float] = field(default_factory=list)
    cost: list[float] = field(default_factory=list)
    col_lo: list[float] = field(default_factory=list)
    col_hi: list[float] = field(default_factory=list)


def periodic_block(
    fm: FlowModel, n_uavs: int, c_energy: float, row_of: dict[int, int], row0: int, col0: int
) -> PeriodicBlock:
    """Columns s_b (b = 0..B-1) then d_b (b = 1..B-1); rows: the B end nodes, then sum s_b = N.

    ``row_of``: the flow's node rows (code hour * 3B + node); ``row0`` / ``col0``: the first free
    row and column index.  ``c_energy``: C of the objective (0 for a feasibility model).
    With ``fm.end_target`` (UAVs per bin that tomorrow needs) the start stays the flow's own and
    s_b is fixed to the target: the day ends on the ground dominating it."""
    B = fm.n_bins
    layer = 3 * B
    s_col = col0 + np.arange(B)
    d_col = col0 + B + np.arange(B - 1)  # d_col[b - 1] moves a UAV from E_b to E_{b-1}
    end_row = row0 + np.arange(B)
    pb = PeriodicBlock()

    def add(r: NDArray, c: NDArray, v: float) -> None:
        pb.rows.append(np.asarray(r, dtype=np.int64))
        pb.cols.append(np.asarray(c, dtype=np.int64))
        pb.vals.append(np.full(np.size(r), v))

    target = fm.end_target
    if target is None:  # hour-0 node rows: outflow - s_b = 0 (a start bin no arc leaves takes nobody)
        starts = [row_of.get(int(fm.start_hour * layer + GROUND * B + b)) for b in range(B)]
        has = np.array([r is not None for r in starts])
        add(np.array([r for r in starts if r is not None]), s_col[has], -1.0)
    # end rows: inflow of the last hour's arcs + d_{b+1} - d_b - s_b = 0
    last = np.flatnonzero(fm.arc_hour == int(fm.arc_hour.max()))
    add(end_row[fm.arc_to[last] - GROUND * B], last, 1.0)
    add(end_row[:-1], d_col, 1.0)  # d_b (b >= 1) arrives at E_{b-1}
    add(end_row[1:], d_col, -1.0)  # and leaves E_b
    add(end_row, s_col, -1.0)
    add(np.full(B, row0 + B), s_col, 1.0)
    pb.row_lo = [0.0] * B + [float(n_uavs)]
    pb.row_hi = list(pb.row_lo)
    if target is None:
        pb.cost = [-c_energy * b * fm.bin_wh for b in range(B)] + [0.0] * (B - 1)
        pb.col_lo = [0.0] * (2 * B - 1)
        pb.col_hi = [float(n_uavs) if h else 0.0 for h in has] + [float(n_uavs)] * (B - 1)
    else:  # the energy term is the flow's own (end arcs and the start offset)
        pb.cost = [0.0] * (2 * B - 1)
        pb.col_lo = [float(k) for k in target] + [0.0] * (B - 1)
        pb.col_hi = [float(k) for k in target] + [float(n_uavs)] * (B - 1)
    return pb


def target_bins(fm: FlowModel, target_wh: NDArray[np.float64], n_uavs: int) -> NDArray[np.int64]:
    """[B] UAVs per bin that an end must dominate for true batteries >= ``target_wh`` [N]: with
    ``floor`` rounding a bin rounds the target up (the bin's value is a floor of the truth), with
    ``ceil`` down (a relaxation)."""
    x = np.asarray(target_wh, dtype=float) / fm.bin_wh
    b = np.ceil(x - 1e-9) if fm.rounding == "floor" else np.floor(x + 1e-9)
    b = np.clip(b, 0, fm.n_bins - 1).astype(np.int64)
    if b.size != n_uavs:
        raise ValueError(f"end target: expected {n_uavs} batteries, got {b.size}")
    return np.bincount(b, minlength=fm.n_bins)


def start_bins(fm: FlowModel, x: NDArray[np.float64]) -> NDArray[np.int64]:
    """[N] each UAV's start bin (fullest first) from a solution ``x`` of all the LP's columns (the
    periodic block's 2B - 1 columns come last)."""
    B = fm.n_bins
    first = np.asarray(x).size - (2 * B - 1)
    s = np.rint(np.asarray(x)[first : first + B]).astype(np.int64)
    return np.repeat(np.arange(fm.n_bins), np.maximum(s, 0))[::-1].copy()
