"""Re-planning the rest of a day from a measured state (``uav-twin run --replan``).

:func:`replan_rest_of_day` is the executor's re-planner (:data:`twin.model.forecast.Replanner`): two
candidates from the measured (level, battery) of each UAV, scored by :func:`twin.model.forecast.forecast`
(per-UAV capacity, failed UAVs grounded): the exact planner from that state and the greedy hourly rule
from the same state.  The better one is returned.
"""

from __future__ import annotations

import contextlib

import numpy as np

from uav_twin.policies.common.problem import problem_from_tables
from uav_twin.policies.exact import solve_exact
from uav_twin.policies.greedy.greedy import greedy_levels
from uav_twin.twin.model.forecast import better, forecast
from uav_twin.twin.model.physics import GROUND


def replan_rest_of_day(
    scenario, served, total, start_hour, initial_wh, initial_level, capacity_wh=None, failed=None
):
    """The remaining hours ``start_hour .. T-1`` from the measured (level, battery) of each UAV (the
    executor's :data:`twin.model.forecast.Replanner`; missions/ never imports policies/).

    Two candidates, scored by :func:`twin.model.forecast.forecast` (per-UAV capacity, failed UAVs grounded):
    the exact planner from that state (policies.exact, one flow source per UAV state; failed UAVs left
    out; it assumes the scenario's capacity for every battery) and the greedy hourly rule run from the
    same state with each battery clipped at what it holds now.  The better one is returned."""
    served = np.asarray(served, dtype=float)
    total = np.asarray(total, dtype=float)
    N = served.shape[1] - 1
    dead = np.zeros(N, bool) if failed is None else np.asarray(failed, bool)
    cands = []
    with contextlib.suppress(Exception):  # no exact plan (infeasible from here, solver limit): greedy only
        cands.append(_exact_tail(scenario, served, total, start_hour, initial_wh, initial_level, dead))
    cands.append(
        _greedy_tail(scenario, served, total, start_hour, initial_wh, initial_level, capacity_wh, dead)
    )
    best = None
    for sched in cands:
        if sched is None:
            continue
        fc = forecast(
            scenario, sched, served, total, start_hour, initial_wh, initial_level, capacity_wh, dead
        )
        if best is None or better(fc, best[1]):
            best = (sched, fc)
    return best[0]


def _exact_tail(scenario, served, total, start_hour, initial_wh, initial_level, dead):
    N = served.shape[1] - 1
    alive = np.nonzero(~dead)[0]
    if not len(alive):
        return None
    sc = scenario.override(**{"fleet.n_uavs": len(alive)}) if len(alive) != N else scenario
    prob = problem_from_tables(sc, served[:, : len(alive) + 1], total)
    res = solve_exact(
        prob,
        bin_wh=2.0,
        time_limit=20.0,
        start_hour=int(start_hour),
        initial_wh=np.asarray(initial_wh, dtype=float)[alive],
        initial_level=np.asarray(initial_level, dtype=np.int64)[alive],
    )
    if res.schedule is None:
        return None
    out = np.full((served.shape[0] - start_hour, N), GROUND, dtype=np.int64)
    out[:, alive] = res.schedule
    return out


def _greedy_tail(scenario, served, total, start_hour, initial_wh, initial_level, capacity_wh, dead):
    prob = problem_from_tables(scenario, served, total)
    T, N = served.shape[0], served.shape[1] - 1
    e = np.asarray(initial_wh, dtype=float).copy()
    prev = np.asarray(initial_level, dtype=np.int64).copy()
    cap = np.full(N, scenario.battery.capacity_wh) if capacity_wh is None else np.asarray(capacity_wh, float)
    out = np.zeros((T - start_hour, N), dtype=np.int64)
    for k, t in enumerate(range(start_hour, T)):
        act = greedy_levels(prob, t, prev, e)
        act[dead] = GROUND
        out[k] = act
        e, _, _, _ = prob.table.step(t, prev, act, e)
        e = np.minimum(e, cap)
        prev = act
    return out
