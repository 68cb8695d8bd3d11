"""P3 planners through the one interface, and the plan / train CLI end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uav_twin.cli import main
from uav_twin.missions.plan import load_plan
from uav_twin.policies.common import make_problem, synthetic_mapping
from uav_twin.policies.greedy import greedy_schedule
from uav_twin.policies.planners import make_schedule
from uav_twin.twin.model.mapping import load_mapping
from uav_twin.twin.model.scenario import Scenario


def test_greedy_feasible_on_default_scenario():
    s = Scenario()
    p = make_problem(s, synthetic_mapping(17))
    sched = greedy_schedule(p)
    ev = p.evaluate(sched)
    assert ev.feasible, (ev.c31_violations[:3], ev.c32_violations)
    assert (ev.n_serving >= p.min_serving).all()


def test_greedy_feasible_on_shipped_mapping_if_present():
    from uav_twin.policies.planners import DEFAULT_MAPPING

    if not DEFAULT_MAPPING.is_file():
        pytest.skip("P2's default mapping is not shipped yet")
    sched, info = make_schedule("greedy", Scenario(), load_mapping(DEFAULT_MAPPING))
    assert info["feasible"] and sched.shape == (24, 17)


def test_make_schedule_interface_exact_beats_greedy():
    s = Scenario().override(**{"fleet.n_uavs": 16})
    m = synthetic_mapping(16)
    g, gi = make_schedule("greedy", s, m)
    e, ei = make_schedule("exact", s, m, time_limit=60)
    assert gi["feasible"] and ei["feasible"]
    assert ei["objective"] >= gi["objective"] - 1e-9
    assert ei["bound"] >= ei["objective"] and e.shape == g.shape == (24, 16)


def test_plan_with_a_smaller_mapping_keeps_the_others_as_spares(tmp_path, capsys):
    mp = tmp_path / "m5.json"
    synthetic_mapping(5).save(mp)
    out = tmp_path / "p.json"
    rc = main(["plan", "--policy", "greedy", "--mapping", str(mp), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc in (0, 1) and "at most 5 of the 17 UAVs serve at once" in err
    sched = np.asarray(json.loads(out.read_text())["schedule"])
    assert sched.shape == (24, 17) and (sched == 1).sum(axis=1).max() <= 5


def test_plan_cli_infeasible_names_hours(tmp_path, capsys):
    mp = tmp_path / "m.json"
    synthetic_mapping(15).save(mp)
    rc = main(
        ["plan", "--policy", "exact", "--mapping", str(mp), "--uavs", "15", "--out", str(tmp_path / "p.json")]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "cannot all be met" in err and "hours" in err


def test_training_references_are_the_exact_optimum_and_greedy(tmp_path):
    """convergence.png's reference lines: the exact optimum (at least greedy's) and greedy's objective,
    computed once per training folder."""
    from uav_twin.policies.actor.train import reference_objectives
    from uav_twin.policies.exact import solve_exact

    p = make_problem(Scenario(), synthetic_mapping(17))
    refs = reference_objectives(p, tmp_path)
    assert refs["exact"] >= refs["greedy"] == pytest.approx(p.evaluate(greedy_schedule(p)).objective)
    exact = solve_exact(p, bound=False, explain=False)
    assert refs["exact"] == pytest.approx(p.evaluate(exact.schedule).objective, rel=1e-6)
    assert json.loads((tmp_path / "references.json").read_text()) == refs


def test_train_then_plan_ddpg_end_to_end(tmp_path, capsys):
    mp = tmp_path / "m3.json"
    profile = (0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0)
    synthetic_mapping(3, profile).save(mp)
    out = tmp_path / "model"
    args = ["train", "--mapping", str(mp), "--uavs", "3", "--episodes", "32", "--n-envs", "8",
            "--gradient-steps", "1", "--learning-starts", "1", "--eval-every", "16",
            "--checkpoint-every", "16", "--seed", "1", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    for f in ("actor.pt", "meta.json", "model.zip", "episodes.csv", "eval.csv", "convergence.png"):
        assert (out / f).is_file(), f
    refs = json.loads((out / "references.json").read_text())  # the plot's reference lines
    assert refs["exact"] is None and refs["greedy"] > 0.0  # 3 UAVs cannot meet every hour's floor
    assert len((out / "episodes.csv").read_text().splitlines()) == 1 + 32
    args[args.index("--episodes") + 1] = "48"  # resume from the checkpoint
    assert main(args) == 0
    assert "resumed" in capsys.readouterr().out
    assert len((out / "episodes.csv").read_text().splitlines()) == 1 + 48
    plan_path = tmp_path / "plan.json"
    rc = main(["plan", "--policy", "ddpg", "--model", str(out), "--mapping", str(mp), "--uavs", "3",
               "--out", str(plan_path)])  # fmt: skip
    assert rc in (0, 1)  # 1: a 48-episode model may still break a constraint; the plan is complete
    plan = load_plan(plan_path)
    assert plan.n_uavs == 3 and plan.generator["policy"] == "ddpg"
    meta = json.loads((out / "meta.json").read_text())
    assert meta["n_uavs"] == 3 and meta["learner"] == "ddpg" and meta["config"]["net_arch"] == [400, 400]
    rc = main(["plan", "--policy", "ddpg", "--model", str(out), "--mapping", str(mp), "--uavs", "2",
               "--out", str(tmp_path / "x.json")])  # fmt: skip
    assert rc == 2 and "fleet.n_uavs 3 != 2" in capsys.readouterr().err
    assert np.asarray(plan.schedule).shape == (24, 3)


def test_shipped_ddpg_model_plans_default_day(tmp_path):
    from uav_twin.policies.planners import DEFAULT_DDPG_MODEL, DEFAULT_MAPPING

    if not (DEFAULT_DDPG_MODEL / "actor.pt").is_file() or not DEFAULT_MAPPING.is_file():
        pytest.skip("no shipped DDPG model / mapping")
    out = tmp_path / "plan.json"
    assert main(["plan", "--policy", "ddpg", "--out", str(out)]) == 0
    plan = load_plan(out)
    assert plan.n_uavs == 17 and plan.evaluate().feasible
    from uav_twin.policies.actor.model import load_meta
    from uav_twin.policies.mbpi import MODEL_PI

    meta = load_meta(DEFAULT_DDPG_MODEL)
    assert meta.learner == "mbpi" and meta.config == MODEL_PI  # trained with the model-pi preset
    assert plan.generator["learner"] == "mbpi" and plan.generator["repair"] == meta.config.repair == "floor"
    # the plan is the day the model was kept for (its evaluation on the hourly model when trained)
    assert meta.eval is not None
    assert plan.generator["objective"] == pytest.approx(meta.eval["objective_repair"], rel=1e-9)


def test_shipped_default_plan_is_feasible():
    from pathlib import Path

    p = Path(__file__).resolve().parents[1] / "uav_twin" / "data" / "default_plan.json"
    plan = load_plan(p)
    ev = plan.evaluate()
    assert ev.feasible and plan.n_uavs == 17 and plan.generator.get("policy") == "exact"


def test_train_battery_order_chosen_actions_then_plan(tmp_path):
    """A model trained with --order battery --store-action chosen remembers both and plans with its order."""
    from uav_twin.policies.actor.model import load_actor
    from uav_twin.policies.actor.plan import ddpg_schedule

    mp = tmp_path / "m3.json"
    profile = (0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0)
    synthetic_mapping(3, profile).save(mp)
    out = tmp_path / "model"
    args = ["train", "--mapping", str(mp), "--uavs", "3", "--episodes", "16", "--n-envs", "8",
            "--gradient-steps", "1", "--learning-starts", "1", "--eval-every", "16", "--order", "battery",
            "--store-action", "chosen", "--target-discrete", "--seed", "2", "--quiet",
            "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    mu, meta = load_actor(out)
    assert meta.config.order == "battery" and meta.config.store_action == "chosen"
    assert meta.config.target_discrete is True
    from uav_twin.twin.model.mapping import load_mapping

    problem = make_problem(Scenario().override(**{"fleet.n_uavs": 3}), load_mapping(mp))
    sched, info = ddpg_schedule(problem, out)
    assert info["order"] == "battery" and sched.shape == (24, 3)
    # the plan is the actor's, acting by rank: replay it by hand through the ordered env
    from uav_twin.policies.actor.plan import rollout, torch_act_fn

    assert np.array_equal(sched, rollout(problem, torch_act_fn(mu), repair="floor", order="battery"))
    # the replay buffer holds level centres (-2/3, 0, 2/3): the discretised chosen actions
    from uav_twin.policies.ddpg.agent import ClippedDDPG

    model = ClippedDDPG.load(out / "model.zip", device="cpu")
    assert model.config.store_action == "chosen"
    with np.load(out / "checkpoint" / "replay.npz") as z:
        acts = z["actions"][: int(z["pos"])]
    assert acts.size and np.allclose(np.sort(np.unique(np.round(acts, 5))), [-2 / 3, 0.0, 2 / 3], atol=1e-5)


def test_critic_calibration_true_values_are_the_greedy_returns():
    """diagnose's true values are the discounted, scaled greedy returns from each hour (any critic)."""
    from uav_twin.policies.actor.diagnose import critic_calibration, summarise
    from uav_twin.policies.ddpg import TABLE_II
    from uav_twin.policies.ddpg.agent import ClippedDDPG
    from uav_twin.policies.p3 import P3Batch
    from uav_twin.policies.p3.vecenv import P3VecEnv

    profile = (0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0)
    problem = make_problem(Scenario().override(**{"fleet.n_uavs": 3}), synthetic_mapping(3, profile))
    model = ClippedDDPG.from_config(P3VecEnv(problem, 2, repair="floor"), TABLE_II.replace(buffer_size=1000))
    rows = critic_calibration(problem, model, repair="floor")
    assert [r.hour for r in rows] == [t for t in range(24) if problem.min_serving[t] > 0]
    sched = greedy_schedule(problem)
    b = P3Batch(problem, 1, repair="floor")
    b.reset()
    rewards = [float(b.step_levels(sched[t][None])[0][0]) for t in range(24)]
    for r in rows:
        want = sum(0.01 * 0.99 ** (k - r.hour) * rewards[k] for k in range(r.hour, 24))
        assert r.true_value == pytest.approx(want, rel=1e-9, abs=1e-9)
        assert np.isfinite(r.q_value) and np.isfinite(r.q_adv)
    s = summarise(rows)
    assert 0.0 <= s["adv_sign_ok"] <= 1.0 and s["q_rel_err"] >= 0.0
