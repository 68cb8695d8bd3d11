"""``train --warm-start rollout``: the actor starts as a clone of the rollout planner's day, which
becomes the day self-imitation starts from; the kept actor is the one whose raw day is feasible."""

from __future__ import annotations

import csv
import json

import pytest

from uav_twin.cli import main
from uav_twin.policies.common import make_problem, synthetic_mapping
from uav_twin.policies.planners import make_schedule
from uav_twin.twin.model.scenario import Scenario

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
    assert warm["rollout_objective"] == pytest.approx(rollout_obj, abs=1e-6)
    with (out / "eval.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    start = rows[0]
    assert start["episode"] == "0" and start["feasible_raw"] == "1"  # the clone flies the day unrepaired
    assert float(start["objective_raw"]) == pytest.approx(rollout_obj, abs=1e-3)
    kept = json.loads((out / "meta.json").read_text())["eval"]
    assert kept["feasible_raw"] and kept["objective_raw"] >= rollout_obj - 1e-3  # never below the start


def test_the_rollout_warm_start_is_for_one_scenario(tmp_path, capsys):
    out = tmp_path / "m"
    argv = ["train", "--family", "default", "--warm-start", "rollout", "--episodes", "1", "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "--warm-start rollout" in err and "--warm-start greedy" in err and "\n" not in err
    assert not out.exists()
