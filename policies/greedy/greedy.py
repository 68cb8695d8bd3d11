"""Greedy P3 baseline.

Each hour, from the battery state reached so far (exactly, via ``TransitionTable.step``):

1. serve with the ``min_serving[t]`` UAVs that end the hour fullest after the move (those
   that cannot serve without breaking C3.1 or emptying the battery are skipped);
2. every other UAV charges where charging pays this hour (``twin.model.physics.charging_pays``),
   and lands otherwise.

A UAV that cannot afford its choice (e.g. too low to stay at the charging level) lands.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.twin.model.physics import CHARGE, GROUND, SERVE

_TOL = 1e-9


def greedy_levels(
    problem: P3Problem, t: int, prev: NDArray, e: NDArray, *, extra_serving: int = 0
) -> NDArray[np.int64]:
    """The greedy levels for hour ``t`` from levels ``prev`` and batteries ``e`` ([N] or [B, N])."""
    tab = problem.table
    single = np.ndim(e) == 1
    prev2 = np.atleast_2d(np.asarray(prev, dtype=np.int64))
    e2 = np.atleast_2d(np.asarray(e, dtype=np.float64))
    B, N = e2.shape
    k = int(problem.min_serving[t])
    k = N if k < 0 else min(N, k + (extra_serving if k > 0 else 0))
    k = min(k, problem.serving_cap)
    e_srv, _, _, low_srv = tab.step(t, prev2, np.full((B, N), SERVE), e2)
    ok_srv = (e_srv >= tab.e_min_wh[SERVE] - _TOL) & (low_srv >= -_TOL)
    key = np.where(ok_srv, e_srv, e_srv - 1e6)  # affordable first, then fullest after serving
    order = np.argsort(-key, axis=1, kind="stable")
    act = np.full((B, N), CHARGE if problem.pays[t] else GROUND, dtype=np.int64)
    np.put_along_axis(act, order[:, :k], SERVE, axis=1)
    rest = act != SERVE
    e_rest, _, _, low_rest = tab.step(t, prev2, act, e2)
    bad = rest & ((e_rest < tab.e_min_wh[act] - _TOL) | (low_rest < -_TOL))
    act[bad] = GROUND
    return act[0] if single else act


def greedy_schedule(problem: P3Problem, *, extra_serving: int = 0) -> NDArray[np.int64]:
    """The greedy schedule [T, N]; ``extra_serving`` UAVs above the minimum serve where possible."""
    tab = problem.table
    T, N = problem.n_hours, problem.n_uavs
    e = problem.initial_wh.copy()
    prev = np.full(N, GROUND, dtype=np.int64)
    out = np.zeros((T, N), dtype=np.int64)
    for t in range(T):
        act = greedy_levels(problem, t, prev, e, extra_serving=extra_serving)
        out[t] = act
        e, _, _, _ = tab.step(t, prev, act, e)
        prev = act
    return out
