"""Exact P3 planner from a measured mid-day state (re-planning): start hour + per-UAV (level, battery)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from uav_twin.policies.common import make_problem, synthetic_mapping
from uav_twin.policies.exact import solve_exact
from uav_twin.twin.model.evaluate import evaluate
from uav_twin.twin.model.scenario import Scenario


def _tiny(profile, c=0.1):
    T = len(profile)
    s = Scenario().override(
        **{"fleet.n_uavs": 2, "fleet.n_hours": T, "users.per_hour": (0,) * T, "service.c_energy": c}
    )
    return make_problem(s, synthetic_mapping(2, profile))


def _brute_tail(p, h, e0, lv0):
    T, N = p.n_hours, p.n_uavs
    best = -np.inf
    for flat in itertools.product(range(3), repeat=(T - h) * N):
        sched = np.array(flat).reshape(T - h, N)
        ev = evaluate(p.scenario, sched, p.served, p.total, start_hour=h, initial_wh=e0, initial_level=lv0)
        if ev.feasible:
            best = max(best, ev.objective)
    return best


def test_tail_from_the_day_start_equals_the_whole_day():
    p = _tiny((0, 1, 1, 0))
    whole = solve_exact(p, bin_wh=0.5, time_limit=30)
    tail = solve_exact(
        p, bin_wh=0.5, time_limit=30, start_hour=0, initial_wh=[600.0, 600.0], initial_level=[0, 0]
    )
    assert tail.schedule.shape == whole.schedule.shape
    assert tail.objective == pytest.approx(whole.objective, abs=1e-6)


@pytest.mark.parametrize(("e0", "lv0"), [([250.0, 590.0], [1, 0]), ([120.0, 400.0], [2, 1])])
def test_tail_from_unequal_uavs_equals_brute_force(e0, lv0):
    p = _tiny((0, 1, 1, 1, 0), c=0.2)
    h = 2
    best = _brute_tail(p, h, e0, lv0)
    res = solve_exact(p, bin_wh=0.25, time_limit=30, start_hour=h, initial_wh=e0, initial_level=lv0)
    if best == -np.inf:
        assert res.schedule is None
        return
    assert res.schedule is not None and res.schedule.shape == (p.n_hours - h, 2)
    ev = evaluate(p.scenario, res.schedule, p.served, p.total, start_hour=h, initial_wh=e0, initial_level=lv0)
    assert ev.feasible
    assert ev.objective == pytest.approx(best, abs=0.25 * 0.2 * 2 + 1e-6)  # within a bin of each battery
