"""``train --warm-start rollout`` / ``generalist`` / ``best``: the actor starts as a clone of one day
(the rollout planner's, the shipped generalist's, the better of the two; each improved by pairwise
exchange), which becomes the day self-imitation starts from; the kept actor is the one whose raw
day is feasible."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from uav_twin.cli import main
from uav_twin.policies.common import make_problem, synthetic_mapping
from uav_twin.policies.planners import make_schedule
from uav_twin.twin.model.scenario import Scenario, save_scenario

#: four UAVs, one serving needed 06:00-18:00: the rollout planner beats greedy and trails exact
PROFILE = (0,) * 6 + (1,) * 12 + (0,) * 6


def test_the_rollout_warm_start_clones_the_rollout_day_and_keeps_a_raw_feasible_actor(tmp_path):
    mp = tmp_path / "m4.json"
    synthetic_mapping(4, PROFILE).save(mp)
    scenario, mapping = Scenario().override(**{"fleet.n_uavs": 4}), synthetic_mapping(4, PROFILE)
    problem = make_problem(scenario, mapping)
    rollout_obj, greedy_obj = (
        problem.evaluate(make_schedule(policy, scenario, mapping, problem=problem)[0]).objective
        for policy in ("rollout", "greedy")
    )
    assert rollout_obj > greedy_obj + 1.0  # the warm start starts above greedy's
    out = tmp_path / "model"
    assert main(["train", "--preset", "model-pi", "--warm-start", "rollout", "--mapping", str(mp),
                 "--uavs", "4", "--episodes", "16", "--n-envs", "8", "--net-arch", "32,32",
                 "--learning-starts", "1", "--eval-every", "8", "--seed", "3", "--quiet",
                 "--out", str(out)]) == 0  # fmt: skip
    warm = json.loads((out / "checkpoint" / "state.json").read_text())["warm"]
    assert warm["exchange_gain"] >= 0.0  # the day improved by pairwise exchange first
    assert warm["rollout_objective"] == pytest.approx(rollout_obj + warm["exchange_gain"], abs=1e-6)
    day_obj = warm["rollout_objective"]
    with (out / "eval.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    start = rows[0]
    assert start["episode"] == "0" and start["feasible_raw"] == "1"  # the clone flies the day unrepaired
    assert float(start["objective_raw"]) == pytest.approx(day_obj, abs=1e-3)
    kept = json.loads((out / "meta.json").read_text())["eval"]
    assert kept["feasible_raw"] and kept["objective_raw"] >= day_obj - 1e-3  # never below the start


@pytest.mark.parametrize("warm", ["rollout", "generalist", "best"])
def test_the_one_day_warm_starts_are_for_one_scenario(tmp_path, capsys, warm):
    out = tmp_path / "m"
    argv = ["train", "--family", "default", "--warm-start", warm, "--episodes", "1", "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert f"--warm-start {warm}" in err and "--warm-start greedy" in err and "\n" not in err
    assert not out.exists()


def _scenario_file(tmp_path, name, **fields):
    path = tmp_path / name
    save_scenario(Scenario().override(**fields), path)
    return path


def test_the_generalist_warm_start_starts_from_the_shipped_generalists_day(tmp_path):
    from uav_twin.policies.actor.plan import ddpg_schedule
    from uav_twin.policies.planners import FAMILY_DDPG_MODEL, default_mapping

    fields = {"fleet.n_uavs": 16, "service.c_energy": 0.2}
    problem = make_problem(Scenario().override(**fields), default_mapping(16)[0])
    day = problem.evaluate(ddpg_schedule(problem, FAMILY_DDPG_MODEL)[0])
    assert day.feasible  # the generalist plans this member without training
    out = tmp_path / "model"
    assert main(["train", "--preset", "model-pi", "--warm-start", "generalist",
                 "--scenario", str(_scenario_file(tmp_path, "m16.toml", **fields)),
                 "--episodes", "16", "--n-envs", "8", "--net-arch", "32,32", "--learning-starts", "1",
                 "--eval-every", "8", "--seed", "3", "--quiet", "--out", str(out)]) == 0  # fmt: skip
    warm = json.loads((out / "checkpoint" / "state.json").read_text())["warm"]
    assert warm["generalist_day"] == 1.0 and warm["exchange_gain"] >= 0.0
    assert warm["generalist_objective"] == pytest.approx(day.objective + warm["exchange_gain"], abs=1e-6)
    day_obj = warm["generalist_objective"]
    with (out / "eval.csv").open() as fh:
        start = next(csv.DictReader(fh))
    assert start["episode"] == "0" and start["feasible_raw"] == "1"  # the one-scenario actor flies it raw
    assert float(start["objective_raw"]) == pytest.approx(day_obj, abs=1e-3)
    kept = json.loads((out / "meta.json").read_text())
    assert kept["eval"]["feasible_raw"] and kept["eval"]["objective_raw"] >= day_obj - 1e-3
    assert kept["config"]["warm_start"] == "generalist"


def test_the_generalist_warm_start_refuses_a_scenario_outside_its_family(tmp_path, capsys):
    outside = _scenario_file(tmp_path, "x.toml", **{"fleet.n_uavs": 16, "service.p_min": 0.99})
    out = tmp_path / "m"
    argv = ["train", "--preset", "model-pi", "--warm-start", "generalist", "--scenario", str(outside),
            "--episodes", "1", "--quiet", "--out", str(out)]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--warm-start generalist" in err and "service.p_min 0.99 outside" in err
    assert "--warm-start rollout" in err and not out.exists()


def test_the_generalist_warm_start_falls_back_to_greedy_where_its_day_breaks_a_constraint():
    from uav_twin.policies.actor.learners import PRESETS, agent_class
    from uav_twin.policies.actor.plan import ddpg_schedule
    from uav_twin.policies.actor.warm import warm_start_generalist
    from uav_twin.policies.p3.vecenv import P3VecEnv
    from uav_twin.policies.planners import FAMILY_DDPG_MODEL, default_mapping

    scenario = Scenario().override(**{"fleet.n_uavs": 15, "service.c_energy": 0.1})
    problem = make_problem(scenario, default_mapping(15)[0])
    assert not problem.evaluate(ddpg_schedule(problem, FAMILY_DDPG_MODEL)[0]).feasible
    config = PRESETS["model-pi"].replace(warm_start="generalist", net_arch=(16, 16), n_envs=4)
    env = P3VecEnv(problem, 4, repair=config.repair, order=config.order)
    model = agent_class(config).from_config(env, config)
    info = warm_start_generalist(model, problem, env, episodes=8, bc_steps=20, critic_steps=20)
    assert np.isnan(info["generalist_objective"]) and info["demo_transitions"] > 0  # greedy's days
    assert env.kept_day is None  # nothing infeasible for self-imitation to start from


def _heldout_member(k: int):
    """Held-out member ``k`` of bench/bench_generalist.py as a problem, with exact's objective."""
    from pathlib import Path

    from uav_twin.policies.planners import default_mapping

    path = Path(__file__).resolve().parents[1] / "bench" / "generalist_heldout.json"
    member = json.loads(path.read_text())["members"][k]
    scenario = Scenario.from_dict(member["scenario"])
    return make_problem(scenario, default_mapping(24)[0]).starting_from(member["start_wh"]), member["exact"]


def _tiny(problem, warm: str):
    from uav_twin.policies.actor.learners import PRESETS, agent_class
    from uav_twin.policies.p3.vecenv import P3VecEnv

    config = PRESETS["model-pi"].replace(warm_start=warm, net_arch=(16, 16), n_envs=4)
    env = P3VecEnv(problem, 4, repair=config.repair, order=config.order)
    return agent_class(config).from_config(env, config), env


def test_where_the_generalists_days_break_a_constraint_its_shielded_day_is_the_day():
    """Held-out member 7: the generalist's repaired and raw days are infeasible, its day through the
    planning shield is not; that day, improved by exchange, is the one cloned and kept."""
    from uav_twin.policies.actor.plan import ddpg_schedule
    from uav_twin.policies.actor.warm import warm_start_generalist
    from uav_twin.policies.planners import FAMILY_DDPG_MODEL

    problem, exact = _heldout_member(7)
    for repair in ("promote-rollout", "none"):
        assert not problem.evaluate(ddpg_schedule(problem, FAMILY_DDPG_MODEL, repair=repair)[0]).feasible
    day, plan_info = ddpg_schedule(problem, FAMILY_DDPG_MODEL)
    shielded = problem.evaluate(day)
    assert shielded.feasible and plan_info["shielded_hours"]
    model, env = _tiny(problem, "generalist")
    info = warm_start_generalist(model, problem, env, episodes=8, bc_steps=20, critic_steps=20)
    assert info["generalist_day"] == 1.0
    assert shielded.objective - 1e-6 <= info["generalist_objective"] <= exact + 1e-6
    assert env.kept_day is not None and env.kept_day.objective == pytest.approx(info["generalist_objective"])


def test_the_best_warm_start_keeps_the_better_of_the_rollout_and_generalist_days():
    from uav_twin.policies.actor.warm import warm_start_best

    problem, exact = _heldout_member(2)  # the rollout planner's day is ahead of the generalist's here
    model, env = _tiny(problem, "best")
    info = warm_start_best(model, problem, env, episodes=8, bc_steps=20, critic_steps=20)
    r, g = info["rollout_candidate"], info["generalist_candidate"]
    assert np.isfinite(r) and np.isfinite(g) and r > g
    assert info["best_objective"] == pytest.approx(r) and info["best_objective"] <= exact + 1e-6
    assert env.kept_day.objective == pytest.approx(r)
    four = make_problem(Scenario().override(**{"fleet.n_uavs": 4}), synthetic_mapping(4, PROFILE))
    model, env = _tiny(four, "best")  # outside the generalist's family: the rollout day alone
    info = warm_start_best(model, four, env, episodes=8, bc_steps=20, critic_steps=20)
    assert np.isnan(info["generalist_candidate"]) and info["best_objective"] == info["rollout_candidate"]
