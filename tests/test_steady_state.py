"""Steady-state (periodic) days: the exact planner's circulation, the heuristics' fixed point, the
plan file's start batteries, the CLI."""

from __future__ import annotations

import itertools
import json
from dataclasses import replace

import numpy as np
import pytest

from uav_twin.cli import main
from uav_twin.missions.plan import load_plan
from uav_twin.policies.common.problem import make_problem, problem_from_tables
from uav_twin.policies.exact import solve_exact
from uav_twin.policies.planners import default_mapping, make_schedule
from uav_twin.twin.model.evaluate import hour_objective, next_day_order, steady_state_problems
from uav_twin.twin.model.physics import GROUND, TransitionTable
from uav_twin.twin.model.scenario import load_scenario

H0, T, N, BIN = 9, 4, 2, 20.0  # a 4-hour day cut from 09:00-13:00, two UAVs, 20 Wh bins


def _noon_problem(c_energy: float = 0.0):
    """Two UAVs, four daytime hours (the transition table of 09:00-13:00)."""
    s = load_scenario(None).override(**{"service.c_energy": c_energy})
    total = np.array([10.0, 10.0, 10.0, 0.0])  # the last hour has no users: everyone may land
    served = np.array([[9.0, 9.0, 10.0], [0.0, 9.0, 10.0], [0.0, 9.0, 10.0], [0.0, 0.0, 0.0]])
    s = s.override(**{"fleet.n_uavs": N})
    full = problem_from_tables(s, np.tile(served, (6, 1)), np.tile(total, 6))
    tab = full.table
    cut = slice(H0, H0 + T)
    table = TransitionTable(
        transit_s=tab.transit_s[cut],
        used_wh=tab.used_wh[cut],
        harvest_wh=tab.harvest_wh[cut],
        peak_wh=tab.peak_wh[cut],
        low_wh=tab.low_wh[cut],
        hold_w=tab.hold_w,
        e_min_wh=tab.e_min_wh,
        capacity_wh=tab.capacity_wh,
    )
    small = problem_from_tables(s, served, total)
    return replace(small, table=table, pays=full.pays[cut])


def _brute_force(prob) -> float:
    """Best periodic objective over every schedule and every start on the bin grid."""
    tab = prob.table
    scheds = np.array(list(itertools.product(range(3), repeat=T * N))).reshape(-1, T, N)
    scheds = scheds[(scheds[:, -1] == GROUND).all(axis=1)]
    grid = np.arange(0.0, tab.capacity_wh + 1e-9, BIN)
    starts = np.array([(a, b) for a in grid for b in grid if a >= b])
    S, K = scheds.shape[0], starts.shape[0]
    sch = np.repeat(scheds, K, axis=0)  # [S*K, T, N]
    e0 = np.tile(starts, (S, 1))
    e, prev = e0.copy(), np.full_like(sch[:, 0], GROUND)
    ok = np.ones(S * K, dtype=bool)
    value = np.zeros(S * K)
    for t in range(T):
        a = sch[:, t]
        e, stored, used, low = tab.step(t, prev, a, e)
        ok &= ((e >= tab.e_min_wh[a] - 1e-9) & (low >= -1e-9)).all(axis=1)
        m = (a == 1).sum(axis=1)
        served = prob.served[t, m]
        ok &= served >= prob.scenario.service.p_min * prob.total[t] - 1e-9
        value += hour_objective(prob.scenario, served, stored.sum(axis=1), used.sum(axis=1))
        prev = a
    ok &= (np.sort(e, axis=1) >= np.sort(e0, axis=1) - 1e-9).all(axis=1)
    return float(value[ok].max())


@pytest.mark.parametrize("c_energy", [0.0, 0.1])
def test_steady_state_optimum_matches_brute_force(c_energy):
    prob = _noon_problem(c_energy)
    res = solve_exact(prob, bin_wh=BIN, periodic=True, time_limit=30)
    brute = _brute_force(prob)
    assert res.schedule is not None and res.start_wh is not None
    ev = prob.starting_from(res.start_wh).evaluate(res.schedule)
    assert ev.feasible and not steady_state_problems(res.start_wh, ev.battery_end_wh[-1], res.schedule[-1])
    assert res.objective <= brute + 1e-6  # floor model: a restriction of the grid's starts
    assert brute <= res.bound + 1e-6  # ceil model: a relaxation of every periodic day
    if c_energy == 0.0:
        assert res.objective == pytest.approx(brute)


def test_steady_state_exact_proves_a_small_fleet_infeasible():
    s = load_scenario(None).override(**{"fleet.n_uavs": 8})
    prob = make_problem(s, default_mapping(17)[0])
    res = solve_exact(prob, bin_wh=10.0, periodic=True, time_limit=60, explain=False)
    assert res.status == "infeasible" and res.schedule is None
    assert "no steady-state schedule for N = 8" in res.message


def test_greedy_steady_state_repeats_and_names_tomorrows_roles():
    s = load_scenario(None).override(**{"fleet.n_uavs": 22})
    sched, info = make_schedule("greedy", s, default_mapping(22)[0], periodic=True)
    prob = make_problem(s, default_mapping(22)[0]).starting_from(info["start_wh"])
    ev = prob.evaluate(sched)
    assert info["steady_state"] and ev.feasible and info["steady_days"] >= 1
    assert (sched[-1] == GROUND).all()
    order = info["next_day"]
    assert sorted(order) == list(range(22))
    end = ev.battery_end_wh[-1]
    assert all(end[i] >= info["start_wh"][order[i]] - 1e-6 for i in range(22))  # each takes a start it can


def test_next_day_order_pairs_fullest_with_fullest():
    assert next_day_order([100.0, 300.0, 200.0], [310.0, 150.0, 220.0]) == [1, 0, 2]
    assert steady_state_problems([100, 300], [310, 150], [0, 0]) == []
    assert "below" in steady_state_problems([100, 300], [290, 150], [0, 0])[0]
    assert "in the air" in steady_state_problems([100, 300], [310, 350], [0, 2])[0]


def test_plan_periodic_cli_writes_start_batteries(tmp_path, capsys):
    out = tmp_path / "steady.json"
    rc = main(["plan", "--policy", "greedy", "--uavs", "22", "--periodic", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    data = json.loads(out.read_text())
    assert data["generator"]["periodic"] is True and len(data["initial_battery_wh"]) == 22
    plan = load_plan(out)
    ev = plan.evaluate()
    assert ev.feasible and not steady_state_problems(
        plan.start_batteries(), ev.battery_end_wh[-1], plan.schedule[-1]
    )
    assert "steady state: starts" in capsys.readouterr().out


def test_plan_periodic_without_steady_state_is_one_line(tmp_path, capsys):
    out = tmp_path / "p.json"
    rc = main(["plan", "--policy", "greedy", "--periodic", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "no steady state for N = 17" in err and "\n" not in err
    assert not out.exists()


def test_ordinary_plans_record_their_start_batteries(tmp_path):
    out = tmp_path / "p.json"
    assert main(["plan", "--policy", "greedy", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["initial_battery_wh"] == [600.0] * 17
    data["initial_battery_wh"] = [700.0] * 17
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    assert main(["evaluate", str(bad)]) == 2
    data["initial_battery_wh"] = [100.0] * 3
    bad.write_text(json.dumps(data))
    assert main(["evaluate", str(bad)]) == 2


def test_plan_starts_from_where_another_plan_ends(tmp_path, capsys):
    day1, day2 = tmp_path / "d1.json", tmp_path / "d2.json"
    assert main(["plan", "--policy", "greedy", "--uavs", "22", "--out", str(day1)]) == 0
    assert main(
        ["plan", "--policy", "greedy", "--uavs", "22", "--start-from", str(day1), "--out", str(day2)]
    ) in (0, 1)
    end1 = load_plan(day1).evaluate().battery_end_wh[-1]
    assert load_plan(day2).start_batteries() == pytest.approx(end1.tolist())
    capsys.readouterr()
    bad = tmp_path / "d3.json"
    assert main(["plan", "--policy", "greedy", "--start-from", str(day1), "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--start-from" in err and "holds 22 UAVs, this plan has 17 (pass --uavs 22)" in err
    assert main(["plan", "--periodic", "--start-from", str(day1), "--out", str(bad)]) == 2
    assert not bad.exists()
