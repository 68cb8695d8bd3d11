"""Exact P3 planner (policies.exact): optimum == brute force on a tiny case, bounds, infeasibility."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from uav_twin.policies.common import make_problem, synthetic_mapping
from uav_twin.policies.exact import solve_exact
from uav_twin.twin.model.scenario import Scenario


def _tiny(initial_wh: float, profile: tuple[int, ...], c: float = 0.1):
    T = len(profile)
    s = Scenario().override(
        **{
            "fleet.n_uavs": 2,
            "fleet.n_hours": T,
            "users.per_hour": (0,) * T,
            "battery.initial_wh": initial_wh,
            "service.c_energy": c,
        }
    )
    return make_problem(s, synthetic_mapping(2, profile))


def _brute(problem):
    T, N = problem.n_hours, problem.n_uavs
    best, arg = -np.inf, None
    for flat in itertools.product(range(3), repeat=T * N):
        sched = np.array(flat).reshape(T, N)
        ev = problem.evaluate(sched)
        if ev.feasible and ev.objective > best + 1e-12:
            best, arg = ev.objective, sched
    return best, arg


@pytest.mark.parametrize(
    ("initial", "profile", "c"),
    [(500.0, (0, 1, 1, 0), 0.1), (600.0, (1, 1, 1, 1), 0.05), (520.0, (0, 2, 1, 1), 0.5)],
)
def test_exact_equals_brute_force(initial, profile, c):
    p = _tiny(initial, profile, c)
    best, _ = _brute(p)
    res = solve_exact(p, bin_wh=0.5, time_limit=30)
    assert res.schedule is not None
    ev = p.evaluate(res.schedule)
    assert ev.feasible
    assert ev.objective == pytest.approx(best, abs=1e-6)
    assert res.bound is not None and res.bound >= best - 1e-6


def test_exact_infeasible_tiny_names_hours():
    p = _tiny(300.0, (0, 1, 1, 2), 0.1)  # 300 Wh each: 4 serving hours cannot be flown
    best, _ = _brute(p)
    assert best == -np.inf
    res = solve_exact(p, bin_wh=1.0, time_limit=30)
    assert res.schedule is None and res.status == "infeasible"
    assert res.infeasible_hours and set(res.infeasible_hours) <= {1, 2, 3}
    assert "cannot all be met" in res.message


def test_exact_default_day_feasible_with_gap():
    s = Scenario()
    p = make_problem(s, synthetic_mapping(17))
    res = solve_exact(p, bin_wh=2.0, time_limit=60)
    ev = p.evaluate(res.schedule)
    assert ev.feasible
    assert res.gap is not None and 0.0 <= res.gap < 0.01
    assert res.bound >= ev.objective
