"""``uav-twin run --replan actor``: a trained actor re-decides the rest of the day from the measured
state (a failed UAV on the ground), scored against the greedy rule from the same state by the one
forecast; the shipped models are picked by the plan's scenario, and a plan no model fits is one line,
exit 2, before anything flies."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from support import free_base_port, run_argv
from uav_twin.cli import main
from uav_twin.commands.run import default_plan_path
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.plan import load_plan
from uav_twin.policies.actor.plan import ddpg_schedule
from uav_twin.policies.common.problem import problem_from_tables
from uav_twin.policies.common.synthetic import synthetic_mapping
from uav_twin.policies.planners import DEFAULT_DDPG_MODEL
from uav_twin.policies.replan import ActorReplanner, _greedy_tail, shipped_model
from uav_twin.twin.model import physics
from uav_twin.twin.model.forecast import better, forecast

N = 3
DAYTIME = (0,) * 9 + (1,) * 6 + (0,) * 9  # one UAV serves in each of hours 9-14


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny seeded model for a 3-UAV day (trained in seconds) and its day as a plan."""
    d = tmp_path_factory.mktemp("actor")
    mp, model, plan = d / "map.json", d / "model", d / "plan.json"
    synthetic_mapping(N + 1, DAYTIME).save(mp)
    args = ["train", "--mapping", str(mp), "--uavs", str(N), "--episodes", "32", "--n-envs", "8",
            "--gradient-steps", "1", "--learning-starts", "1", "--eval-every", "16", "--seed", "1",
            "--quiet", "--out", str(model)]  # fmt: skip
    assert main(args) == 0
    args = ["plan", "--policy", "ddpg", "--model", str(model), "--mapping", str(mp), "--uavs", str(N),
            "--out", str(plan)]  # fmt: skip
    assert main(args) == 0
    return model, load_plan(plan)


def _problem(plan):
    return problem_from_tables(plan.scenario, plan.served_users, plan.total_users)


def test_the_actor_from_the_start_of_the_day_flies_its_own_day(tiny):
    model, plan = tiny
    prob = _problem(plan)
    rp = ActorReplanner(prob, model)
    tail = rp.actor_tail(0, prob.initial_wh, np.full(N, physics.GROUND), np.zeros(N, bool))
    own, _info = ddpg_schedule(prob, model, repair="floor")
    np.testing.assert_array_equal(tail, own)


def test_a_failed_uav_stays_on_the_ground_and_the_better_candidate_is_kept(tiny):
    model, plan = tiny
    prob = _problem(plan)
    rp = ActorReplanner(prob, model)
    s, served, total = plan.scenario, np.asarray(plan.served_users), np.asarray(plan.total_users)
    hour = 10
    ev = prob.evaluate(plan.schedule_array())
    e, lv = ev.battery_end_wh[hour - 1] * 0.8, plan.schedule_array()[hour - 1]
    failed = np.array([False, True, False])
    cap = np.full(N, s.battery.capacity_wh)
    out = np.asarray(rp(s, served, total, hour, e, lv, cap, failed))
    assert out.shape == (prob.n_hours - hour, N)
    assert (out[:, 1] == physics.GROUND).all()
    fc = forecast(s, out, served, total, hour, e, lv, cap, failed)
    for cand in (
        rp.actor_tail(hour, e, lv, failed),
        _greedy_tail(s, served, total, hour, e, lv, cap, failed),
    ):
        assert (cand[:, 1] == physics.GROUND).all()
        assert not better(forecast(s, cand, served, total, hour, e, lv, cap, failed), fc)


def test_the_shipped_model_is_picked_by_the_scenario():
    plan = load_plan(default_plan_path())
    assert shipped_model(_problem(plan)) == DEFAULT_DDPG_MODEL  # the paper's scenario, 17 UAVs


def test_a_plan_no_shipped_model_fits_is_one_line_and_nothing_flies(tmp_path):
    plan = tmp_path / "p.json"
    demo_plan([[1, 0, 0], [0, 1, 0]], spread_m=40.0).save(plan)  # 3 UAVs, 2 h: no shipped model's
    out = tmp_path / "day.mcap"
    r = subprocess.run(run_argv(plan, out, "--replan", "actor"), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert "--replan actor: no shipped model plans this scenario" in line and "--replan-model DIR" in line
    assert not out.exists() and not (tmp_path / "summary.json").exists()


def test_run_replan_actor_flies_the_day_around_a_battery_fault(tiny, tmp_path):
    """A battery fault breaks the rest of the tiny plan: the actor re-plans it (its wall time in the
    summary) and the day is flown on."""
    model, plan = tiny
    p = tmp_path / "plan.json"
    plan.save(p)
    flags = ("--speed", "max", "--hours", "9-13", "--base-port", str(free_base_port(N)))
    flags += ("--fault", "uav=0,at=09:20,battery=0.3", "--replan", "actor", "--replan-model", str(model))
    r = subprocess.run(
        run_argv(p, tmp_path / "day.mcap", *flags), capture_output=True, text=True, timeout=240
    )
    assert r.returncode in (0, 1), r.stderr[-2000:]
    dev = json.loads((tmp_path / "summary.json").read_text())["deviation"]
    tried = [f for f in dev["forecasts"] if f.get("breaks") and "replanned" in f]
    assert tried, dev["forecasts"]
    assert all("replan_s" in f and "replan_forecast" in f for f in tried), tried  # the actor was asked
    assert any(f["replanned"] for f in tried) == bool(dev["replans"])
