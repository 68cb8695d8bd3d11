"""A planning shield over the repair (not the paper): keep the day finishable by a backup planner.

The repair (:func:`policies.p3.env.repair_levels`) judges one hour at a time, so an actor can
still fly into a state from which no later hour meets the floor (the fleet's charge spread
thin over many half-full batteries at dusk, or its servers drained by a busy morning).  The
shield is the simplex rule of safe control: an hour's levels are kept only while one of two
*backup* planners can still finish the day from the state they leave, keeping C3.1, C3.2 and a
non-empty battery in every remaining hour (exact hourly table):

* ``greedy``: :func:`policies.greedy.greedy_levels` (the fullest UAVs serve the floor);
* ``reserve``: in hours where charging pays, the floor is served first by the UAVs whose
  charge would spill at capacity and then by the emptiest that can serve safely, so that the
  others fill up for the hours with no sun; elsewhere as ``greedy``.

Where the kept levels fail the test, the actor's servers beyond the floor are sent back to
charge (or land), the emptiest first, one at a time; where that is not enough, the first
backup whose own levels for the hour pass the test is flown for that hour.  By induction, a day
from which a backup is feasible at the start stays feasible whatever the actor asks.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.twin.model.physics import CHARGE, GROUND, SERVE

_TOL = 1e-9
Backup = Literal["greedy", "reserve"]
BACKUPS: tuple[Backup, ...] = ("greedy", "reserve")


def backup_levels(problem: P3Problem, t: int, prev: NDArray, e: NDArray, rule: Backup) -> NDArray[np.int64]:
    """A backup planner's levels [B, N] for hour ``t`` from levels ``prev`` and batteries ``e``
    [B, N] (Wh)."""
    from uav_twin.policies.greedy import greedy_levels
    from uav_twin.policies.p3.env import safe_end_wh

    if rule == "greedy" or not problem.pays[t]:
        return greedy_levels(problem, t, prev, e)
    tab, (B, N) = problem.table, e.shape
    k = int(problem.min_serving[t])
    k = min(N if k < 0 else k, problem.serving_cap)
    tt = np.full((B, N), t)
    e_srv, _, _, low = tab.step(tt, prev, np.full((B, N), SERVE), e)
    e_chg = tab.step(tt, prev, np.full((B, N), CHARGE), e)[0]
    safe = (e_srv >= safe_end_wh(tab, t, SERVE, problem.n_hours) - _TOL) & (low >= -_TOL)
    spill = e_chg >= tab.capacity_wh - 1e-6
    key = np.where(safe, np.where(spill, 1e6 + e_srv, -e_srv), e_srv - 1e9)
    order = np.argsort(-key, axis=1, kind="stable")
    act = np.full((B, N), CHARGE, dtype=np.int64)
    np.put_along_axis(act, order[:, :k], SERVE, axis=1)
    e_rest, _, _, low_rest = tab.step(tt, prev, act, e)
    act[(act != SERVE) & ((e_rest < tab.e_min_wh[act] - _TOL) | (low_rest < -_TOL))] = GROUND
    return act


def finishes(
    problem: P3Problem, t0: int, prev: NDArray, e: NDArray, act: NDArray, rule: Backup
) -> NDArray[np.bool_]:
    """[B]: levels ``act`` [B, N] in hour ``t0``, then ``rule`` to the end of the day, keep C3.1, C3.2
    and a non-empty battery in every one of those hours (:func:`policies.p3.env.day_value`)."""
    from uav_twin.policies.p3.env import day_value

    def rest(p: P3Problem, t: int, prev: NDArray, e: NDArray) -> NDArray[np.int64]:
        return backup_levels(p, t, prev, e, rule)

    return day_value(problem, t0, prev, e, act, rest)[0]


def finishable(problem: P3Problem, t0: int, prev: NDArray, e: NDArray, act: NDArray) -> NDArray[np.bool_]:
    """[B]: some backup finishes the day feasibly after ``act`` in hour ``t0`` (:func:`finishes`)."""
    ok = np.zeros(e.shape[0], dtype=bool)
    for rule in BACKUPS:
        todo = ~ok
        if todo.any():
            ok[todo] = finishes(problem, t0, prev[todo], e[todo], act[todo], rule)
    return ok


def shield_levels(problem: P3Problem, t: int, prev: NDArray, e: NDArray, act: NDArray) -> NDArray[np.int64]:
    """The shielded levels [B, N] for hour ``t`` (see the module docstring); ``act`` [B, N] is kept
    in every row where a backup can still finish the day after it."""
    act = np.asarray(act, dtype=np.int64).copy()
    e = np.asarray(e, dtype=np.float64)
    ok = finishable(problem, t, prev, e, act)
    if ok.all():
        return act
    tab, (B, N) = problem.table, act.shape
    k = int(problem.min_serving[t])
    k = N if k < 0 else k
    tt = np.full((B, N), t)
    e_srv = tab.step(tt, prev, np.full((B, N), SERVE), e)[0]
    e_chg, _, _, low_chg = tab.step(tt, prev, np.full((B, N), CHARGE), e)
    back = np.where(
        problem.pays[t] & (e_chg >= tab.e_min_wh[CHARGE] - _TOL) & (low_chg >= -_TOL), CHARGE, GROUND
    )
    rows = np.arange(B)
    trial = act.copy()
    for _ in range(N):  # the actor's servers beyond the floor back to charge, the emptiest first
        go = ~ok & ((trial == SERVE).sum(axis=1) > k)
        if not go.any():
            break
        i = np.argmin(np.where(trial == SERVE, e_srv, np.inf), axis=1)
        trial[rows[go], i[go]] = back[rows[go], i[go]]
        passed = go.copy()
        passed[go] = finishable(problem, t, prev[go], e[go], trial[go])
        act[passed], ok = trial[passed], ok | passed
    for rule in BACKUPS:  # else a backup's own hour
        todo = np.flatnonzero(~ok)
        if todo.size == 0:
            break
        b = backup_levels(problem, t, prev[todo], e[todo], rule)
        passed = finishes(problem, t, prev[todo], e[todo], b, rule)
        act[todo[passed]], ok[todo[passed]] = b[passed], True
    return act
