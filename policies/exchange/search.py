"""Pairwise exchange: a local search over which UAV flies which part of a day (not the paper).

Two UAVs that trade their levels over hours ``t1 .. t2 - 1`` leave every hour's count of
grounded, serving and charging UAVs as it was, so the served users and C3.2 do not change; only
the two batteries do.  Which UAV charges when still matters: a battery that reaches capacity while
charging spills the rest of the hour's harvest, and a move between levels costs what it costs
from where the UAV is.  A day with the right counts can therefore sit a few percent below the
optimum only through its assignment (a fortified rollout's day is often such a day: its moves
are made hour by hour in battery-ranked slots).

Local search by 2-exchange (the 2-opt of assignment problems): every
pair of UAVs and every segment of the day is one candidate, each candidate's two batteries are
flown through the exact hourly table (``twin.model.physics.TransitionTable``), in one batch per
start hour, and the move that gains most energy, C x (harvest - consumption), and keeps both
batteries above each level's E_min (C3.1) and above empty is applied, until none gains
(:func:`exchange_schedule` says in which order).  Cost: N (N - 1) / 2 x (T - t1) candidates from
hour t1, flown in one batch; a day's search is about 0.5 s on one core for N = 15-24.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.p3.env import safe_end_wh
from uav_twin.twin.model.physics import GROUND

_TOL = 1e-9  # the evaluator's own tolerance on C3.1 and the empty battery, Wh
_GAIN = 1e-6  # a move must gain more than this (objective units) to be applied


@dataclass(frozen=True)
class ExchangeResult:
    """What :func:`exchange_schedule` found."""

    schedule: NDArray[np.int64]  # [T, N] the improved day (levels per UAV)
    objective: float  # its objective (-inf where the day it started from is infeasible)
    start_objective: float  # the objective of the day it started from
    moves: int  # exchanges applied
    wall_s: float


def _suffix_energy(
    problem: P3Problem,
    sched: NDArray[np.int64],
    t1: int,
    e_start: NDArray[np.float64],
    landing_margin: bool = False,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_]]:
    """Every pair's every segment from hour ``t1``: (i, j, t2, gain in Wh, feasible), flat.

    ``e_start`` [N] is each battery at the start of hour ``t1`` in ``sched``.  ``landing_margin``:
    each hour must also leave the battery enough to land in the next and stay above E_min there
    (the feasibility repair's *safe*, :func:`policies.p3.env.safe_end_wh`).
    """
    tab = problem.table
    T, N = sched.shape
    H = T - t1
    ii, jj = np.triu_indices(N, k=1)
    P = ii.shape[0]
    lv_i, lv_j = sched[t1:, ii].T, sched[t1:, jj].T  # [P, H]
    seg = np.arange(H)[None, :] < np.arange(1, H + 1)[:, None]  # [K = H, H]: hour h in segment k
    new_i = np.where(seg[None], lv_j[:, None, :], lv_i[:, None, :])  # [P, K, H]
    new_j = np.where(seg[None], lv_i[:, None, :], lv_j[:, None, :])
    lanes = np.concatenate([new_i, new_j, lv_i[:, None, :], lv_j[:, None, :]], axis=1)  # [P, 2K + 2, H]
    prev0 = sched[t1 - 1] if t1 > 0 else np.full(N, GROUND, dtype=np.int64)
    rep_i, rep_j = np.repeat(ii[:, None], H, 1), np.repeat(jj[:, None], H, 1)
    owner = np.concatenate([rep_i, rep_j, ii[:, None], jj[:, None]], axis=1)  # the UAV of each lane
    e = e_start[owner].astype(float)
    prev = prev0[owner]
    net = np.zeros(e.shape)
    ok = np.ones(e.shape, dtype=bool)
    for h in range(H):
        a = lanes[..., h]
        e, stored, used, low = tab.step(t1 + h, prev, a, e)
        net += stored - used
        need = safe_end_wh(tab, t1 + h, a, T) if landing_margin else tab.e_min_wh[a]
        ok &= (e >= need - _TOL) & (low >= -_TOL)
        prev = a
    K = H
    gain = net[:, :K] + net[:, K : 2 * K] - (net[:, 2 * K] + net[:, 2 * K + 1])[:, None]
    feas = ok[:, :K] & ok[:, K : 2 * K]
    same = (new_i == lv_i[:, None, :]).all(axis=2)  # the two UAVs fly the same levels there
    feas &= ~same
    t2 = np.broadcast_to(t1 + 1 + np.arange(K)[None, :], (P, K))
    return (np.repeat(ii, K), np.repeat(jj, K), t2.ravel(), gain.ravel(), feas.ravel())


def _apply(s: NDArray[np.int64], i: int, j: int, t1: int, t2: int) -> NDArray[np.int64]:
    """``s`` with UAVs i and j trading their levels over hours t1 .. t2 - 1 (a copy)."""
    out = s.copy()
    out[t1:t2, i], out[t1:t2, j] = s[t1:t2, j], s[t1:t2, i]
    return out


def exchange_schedule(
    problem: P3Problem,
    schedule: ArrayLike,
    *,
    max_moves: int = 400,
    tries: int = 4,
    flown: Callable[[NDArray[np.int64]], NDArray[np.int64]] | None = None,
) -> ExchangeResult:
    """Improve ``schedule`` [T, N] by pairwise exchange, at most ``max_moves`` moves.

    Sweeps the start hour t1 from 0 to T - 1 and, at each, applies the exchange starting there
    that gains most (of the ``tries`` best, the first the evaluator confirms) until none does;
    sweeps again until a whole sweep gains nothing.  Each applied move is checked by the
    evaluator (``problem.evaluate``), so a day with an end target (a steady-state day) keeps it.
    A day that starts infeasible, a fleet of one or C = 0 (the energy term is what an exchange
    changes) comes back unchanged.  ``flown`` (optional) maps a day to the day a training env flies
    for it (its feasibility repair's); a move is then applied only where that is the day itself,
    and the candidates keep the repair's landing margin.
    """
    t0 = time.perf_counter()
    s = np.array(schedule, dtype=np.int64)
    ev = problem.evaluate(s)
    start = float(ev.objective) if ev.feasible else -np.inf
    val, moves = start, 0
    gained = ev.feasible and s.shape[1] > 1 and problem.c_energy > 0
    while gained and moves < max_moves:
        gained = False
        for t1 in range(s.shape[0]):
            while moves < max_moves:
                i, j, t2, gain, feas = _suffix_energy(
                    problem, s, t1, ev.battery_start_wh[t1], landing_margin=flown is not None
                )
                idx = np.nonzero(feas & (gain > _TOL))[0]
                for q in idx[np.argsort(-gain[idx])[:tries]]:
                    s2 = _apply(s, int(i[q]), int(j[q]), t1, int(t2[q]))
                    ev2 = problem.evaluate(s2)
                    if not (ev2.feasible and ev2.objective > val + _GAIN):
                        continue
                    if flown is None or (flown(s2) == s2).all():  # the env flies it as it is
                        s, ev, val = s2, ev2, float(ev2.objective)
                        moves, gained = moves + 1, True
                        break
                else:
                    break
    return ExchangeResult(
        schedule=s, objective=val, start_objective=start, moves=moves, wall_s=time.perf_counter() - t0
    )
