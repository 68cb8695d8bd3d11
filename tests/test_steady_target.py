"""Steady-state days planned under an end target: the evaluator's and the P3 batch's check, the
rollout planner's steady state from greedy's start, and an actor trained for a steady state."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from uav_twin.cli import main
from uav_twin.missions.plan import load_plan
from uav_twin.policies.common.problem import make_problem
from uav_twin.policies.common.steady import START_SCALES, steady_state_day
from uav_twin.policies.common.synthetic import synthetic_mapping
from uav_twin.policies.greedy import greedy_schedule
from uav_twin.policies.p3.env import P3Batch
from uav_twin.policies.planners import default_mapping, make_schedule
from uav_twin.twin.model.evaluate import steady_state_problems
from uav_twin.twin.model.scenario import load_scenario

NIGHT = (1, 1, 1, 1) + (0,) * 20  # one UAV serves in each of hours 0-3


def _night(n_uavs: int = 2):
    s = load_scenario(None).override(**{"fleet.n_uavs": n_uavs})
    return s, synthetic_mapping(4, NIGHT)


def test_a_day_ending_below_its_end_target_is_infeasible_for_the_evaluator_and_the_batch():
    s = load_scenario(None).override(**{"fleet.n_uavs": 22})
    prob = make_problem(s, default_mapping(22)[0])
    sched = greedy_schedule(prob)
    end = prob.evaluate(sched).battery_end_wh[-1]
    assert prob.evaluate(sched).feasible
    above = end.copy()
    above[3] += 1.0  # one UAV 1 Wh short of its target
    for target, ok in ((end - 1.0, True), (above, False)):
        p = replace(prob, end_target_wh=target)
        ev = p.evaluate(sched)
        assert ev.feasible is ok and bool(ev.end_target) is not ok
        b = P3Batch(p, 1)
        flags = [bool(b.step_levels(sched[t][None])[1]["c31"][0]) for t in range(p.n_hours)]
        assert not any(flags[:-1]) and flags[-1] is not ok  # only the last hour checks the target
    why = replace(prob, end_target_wh=above).evaluate(sched).end_target
    assert len(why) == 1 and "fullest UAV ends at" in why[0] and "below" in why[0]


def test_steady_from_sets_the_start_and_a_target_equal_to_it_and_a_new_start_drops_it():
    s, mp = _night()
    prob = make_problem(s, mp)
    q = prob.steady_from([300.0, 200.0])
    np.testing.assert_allclose(q.initial_wh, [300.0, 200.0])
    np.testing.assert_allclose(q.end_target_wh, [300.0, 200.0])
    assert q.starting_from([100.0, 100.0]).end_target_wh is None


def test_rollout_periodic_plans_from_greedys_steady_start_under_the_target():
    """The rollout planner's steady state starts where greedy's does (or a scaled copy), is a
    steady-state day, and is at least greedy's."""
    s, mp = _night()
    prob = make_problem(s, mp)
    g = steady_state_day(prob, greedy_schedule)
    g_obj = prob.starting_from(g.start_wh).evaluate(g.schedule).objective
    sched, info = make_schedule("rollout", s, mp, periodic=True, starts=(0,), passes=2)
    start = np.asarray(info["start_wh"])
    assert any(np.allclose(start, np.minimum(a * g.start_wh, prob.table.capacity_wh)) for a in START_SCALES)
    ev = prob.starting_from(start).evaluate(sched)
    assert info["steady_state"] and ev.feasible
    assert not steady_state_problems(start, ev.battery_end_wh[-1], sched[-1])
    assert ev.objective >= g_obj - 1e-6


def test_an_actor_trained_for_the_steady_state_plans_it_from_its_training_start(tmp_path):
    """train --start-battery steady: the day starts from the rollout planner's steady-state start and
    must end above it; the model records that start and plan --policy ddpg --periodic flies from it."""
    s, mp = _night()
    mpath = tmp_path / "night.json"
    mp.save(mpath)
    out = tmp_path / "model"
    args = ["train", "--preset", "model-pi", "--mapping", str(mpath), "--uavs", "2", "--episodes", "16",
            "--n-envs", "8", "--gradient-steps", "1", "--eval-every", "16", "--seed", "1",
            "--start-battery", "steady", "--warm-start", "rollout", "--net-arch", "64,64", "--quiet",
            "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    meta = json.loads((out / "meta.json").read_text())
    _, rollout = make_schedule("rollout", s, mp, periodic=True)  # the rollout planner's steady start
    np.testing.assert_allclose(meta["steady_start_wh"], rollout["start_wh"])
    refs = json.loads((out / "references.json").read_text())
    assert refs["exact"] is not None  # exact's own steady state, the reference of a steady-state day
    plan_path = tmp_path / "plan.json"
    rc = main(["plan", "--policy", "ddpg", "--periodic", "--model", str(out), "--mapping", str(mpath),
               "--uavs", "2", "--out", str(plan_path)])  # fmt: skip
    assert rc == 0
    plan = load_plan(plan_path)
    np.testing.assert_allclose(plan.start_batteries(), rollout["start_wh"])
    ev = plan.evaluate()
    assert ev.feasible
    assert not steady_state_problems(plan.start_batteries(), ev.battery_end_wh[-1], plan.schedule_array()[-1])


def test_start_battery_steady_without_a_greedy_steady_state_is_one_line(tmp_path, capsys):
    out = str(tmp_path / "m")
    rc = main(["train", "--start-battery", "steady", "--episodes", "1", "--quiet", "--out", out])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--start-battery steady trains from a steady state" in err and "\n" not in err


@pytest.mark.parametrize("flag", ["--family"])
def test_a_generalist_refuses_the_steady_start(tmp_path, capsys, flag):
    rc = main(["train", flag, "default", "--start-battery", "steady", "--episodes", "1", "--quiet",
               "--out", str(tmp_path / "m")])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--start-battery steady" in err and "\n" not in err


def test_the_shipped_steady_state_actor_plans_a_steady_day_at_n21_above_greedys():
    """--model steady: the actor's own day (raw, and through its repair) from its recorded start is
    a steady-state day at the perpetual size, better than greedy's steady state."""
    s = load_scenario(None).override(**{"fleet.n_uavs": 21})
    mp = default_mapping(21)[0]
    _, greedy = make_schedule("greedy", s, mp, periodic=True)
    for repair in (None, "none"):
        _, info = make_schedule("ddpg", s, mp, periodic=True, model="steady", repair=repair)
        assert info["steady_state"] and info["feasible"] and info["steady_days"] == 1
        assert info["objective"] > greedy["objective"]
