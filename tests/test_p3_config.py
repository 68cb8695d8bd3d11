"""The learners' configs: Table II, the presets, validation, meta.json, a model for another scenario."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest

from uav_twin.cli import main
from uav_twin.policies.actor.learners import PRESETS, config_from_dict
from uav_twin.policies.actor.model import ModelMeta, from_v1, load_meta
from uav_twin.policies.common import make_problem, synthetic_mapping
from uav_twin.policies.common.config import ConfigError
from uav_twin.policies.ddpg import TABLE_II, DDPGConfig
from uav_twin.policies.mbpi import MODEL_PI, MBPIConfig
from uav_twin.policies.planners import DEFAULT_DDPG_MODEL
from uav_twin.twin.model.scenario import Scenario

V1_META = Path(__file__).resolve().parent / "data" / "ddpg_meta_v1.json"  # the earlier meta.json format

# Table II of the seed paper ("Reinforcement Learning Parameters"), value by value
PAPER_TABLE_II = {
    "net_arch": (400, 400),  # 2 hidden layers, each with 400 hidden nodes (ReLU; tanh actor output)
    "learning_rate": 1e-4,  # for critic and actor
    "weight_decay": 1e-4,  # L2 with lambda = 0.0001
    "max_grad_norm": 1.0,  # gradient threshold 1
    "tau": 0.001,  # smooth factor for target networks (update frequency 1: every update)
    "batch_size": 512,
    "noise_var": 1.5,  # action noise (sigma^2_max, decay, sigma^2_min)
    "noise_decay": 1e-4,
    "noise_var_min": 0.2,
    "buffer_size": 1_000_000,
    "gamma": 0.99,
}


def test_table_ii_preset_is_the_papers_table_and_nothing_else():
    assert PRESETS["table-ii"] is TABLE_II and DDPGConfig() == TABLE_II and TABLE_II.NAME == "ddpg"
    assert {k: getattr(TABLE_II, k) for k in PAPER_TABLE_II} == PAPER_TABLE_II
    # every option beyond the paper is off; the paper's fixed UAV order
    assert TABLE_II.preact_l2 == 0.0 and TABLE_II.preact_margin == 0.0 and not TABLE_II.target_discrete
    assert TABLE_II.store_action == "applied" and TABLE_II.warm_start == "none" and TABLE_II.order == "index"
    assert not hasattr(TABLE_II, "sil_weight") and not hasattr(TABLE_II, "critic_target")


def test_the_agent_is_built_from_its_config():
    import torch as th

    from uav_twin.policies.ddpg.agent import ClippedDDPG
    from uav_twin.policies.p3.vecenv import P3VecEnv

    p = make_problem(Scenario().override(**{"fleet.n_uavs": 3}), synthetic_mapping(3))
    cfg = TABLE_II.replace(buffer_size=1000)
    model = ClippedDDPG.from_config(P3VecEnv(p, 2, repair="floor"), cfg, seed=0)
    assert model.config is cfg and model.tau == cfg.tau and model.gamma == cfg.gamma
    assert model.batch_size == 512 and model.buffer_size == 1000 and model.learning_rate == 1e-4
    assert model.learning_starts == 50 * 24 and model.gradient_steps == 4
    widths = [m.out_features for m in model.actor.mu if isinstance(m, th.nn.Linear)]
    assert widths == [400, 400, 3] and isinstance(model.actor.mu[-1], th.nn.Tanh)
    assert model.actor.optimizer.defaults["weight_decay"] == 1e-4
    assert model.action_noise is not None and model.action_noise.var == pytest.approx(1.5)


def test_model_pi_preset_is_the_model_based_learners_defaults():
    assert PRESETS["model-pi"] is MODEL_PI and MBPIConfig() == MODEL_PI and MODEL_PI.NAME == "mbpi"
    assert isinstance(MODEL_PI, DDPGConfig)  # a DDPG actor: Table II's networks, rates, batch, buffer
    same = ("net_arch", "learning_rate", "weight_decay", "max_grad_norm", "tau", "batch_size", "buffer_size")
    assert all(getattr(MODEL_PI, k) == PAPER_TABLE_II[k] for k in same)
    assert (MODEL_PI.critic_target, MODEL_PI.refresh_every, MODEL_PI.actor_share) == ("rollout-adv", 500, 0.1)
    assert (MODEL_PI.repair_pull, MODEL_PI.sil_weight, MODEL_PI.explore_return) == (3.0, 1.0, 0.5)
    assert (MODEL_PI.noise_var, MODEL_PI.noise_var_min, MODEL_PI.explore_eps) == (0.05, 0.05, 0.03)
    assert (MODEL_PI.order, MODEL_PI.repair, MODEL_PI.preact_l2, MODEL_PI.preact_margin) == (
        "battery", "floor", 0.1, 2.0,
    )  # fmt: skip


def test_every_option_has_a_doc_and_survives_its_json_form():
    for cfg in PRESETS.values():
        for f in dataclasses.fields(cfg):
            assert f.metadata.get("doc"), f.name
        assert config_from_dict(cfg.NAME, json.loads(json.dumps(cfg.to_dict()))) == cfg


@pytest.mark.parametrize(
    "cls,field,value,accepts",
    [
        (DDPGConfig, "learning_rate", 0.0, "a number > 0"),
        (DDPGConfig, "tau", 2.0, "a number in [0, 1]"),
        (DDPGConfig, "batch_size", 0, "an integer >= 1"),
        (DDPGConfig, "batch_size", 1.5, "an integer"),
        (DDPGConfig, "gamma", True, "a number"),
        (DDPGConfig, "net_arch", [], "a non-empty list of integers >= 1"),
        (DDPGConfig, "repair", "always", "one of none, floor, promote, promote-rollout"),
        (DDPGConfig, "store_action", "kept", "one of applied, chosen, raw"),
        (MBPIConfig, "sil_weight", -1.0, ">= 0"),
        (MBPIConfig, "explore_return", 1.5, "in [0, 1]"),
        (MBPIConfig, "critic_target", "q", "one of td, rollout-adv"),
    ],
)
def test_a_bad_value_is_one_line_naming_the_field_and_what_it_accepts(cls, field, value, accepts):
    with pytest.raises(ConfigError) as err:
        cls(**{field: value})
    msg = str(err.value)
    assert msg.startswith(f"{field}: expected ") and accepts in msg and "\n" not in msg
    assert err.value.field == field


def test_an_option_of_another_learner_is_refused():
    with pytest.raises(ConfigError, match=r"^sil_weight: not an option of ddpg"):
        DDPGConfig.from_dict({"sil_weight": 1.0})
    with pytest.raises(ConfigError, match="learner: expected one of ddpg, mbpi"):
        config_from_dict("td3", {})


@pytest.mark.parametrize(
    "argv,flag,says",
    [
        (["--learning-rate", "0"], "--learning-rate", "expected a number > 0"),
        (["--preset", "model-pi", "--actor-share", "2"], "--actor-share", "in [0, 1]"),
        (["--sil-weight", "1"], "--sil-weight", "use --preset model-pi"),
        (["--episodes", "0"], "--episodes", "an integer >= 1"),
        (["--time-limit", "0"], "--time-limit", "a number > 0"),
    ],
)
def test_train_cli_prints_the_bad_flag_in_one_line_and_exits_2(tmp_path, capsys, argv, flag, says):
    out = tmp_path / "m"
    assert main(["train", "--uavs", "3", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"error: {flag}: " in err[0] and says in err[0]
    assert not out.exists()


def test_model_meta_round_trips_and_is_validated_on_load(tmp_path, capsys):
    meta = ModelMeta(MODEL_PI.replace(sil_weight=0.5), n_uavs=17, n_hours=24, seed=3, episodes=10)
    assert ModelMeta.from_dict(json.loads(json.dumps(meta.to_dict()))) == meta
    d = tmp_path / "model"
    shutil.copytree(DEFAULT_DDPG_MODEL, d)
    data = json.loads((d / "meta.json").read_text())
    assert data["format"] == "uav-twin.ddpg/2" and data["learner"] == "mbpi"
    data["config"]["explore_eps"] = 2.0
    (d / "meta.json").write_text(json.dumps(data))
    assert main(["plan", "--policy", "ddpg", "--model", str(d), "--out", str(tmp_path / "p.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert "meta.json: explore_eps: expected a number in [0, 1], got 2.0" in err and "\n" not in err
    assert not (tmp_path / "p.json").exists()


def test_a_meta_json_of_the_earlier_format_loads_as_the_same_config(tmp_path):
    v1 = json.loads(V1_META.read_text())
    assert v1["format"] == "uav-twin.ddpg/1" and "table_ii" in v1
    shipped = load_meta(DEFAULT_DDPG_MODEL)  # the shipped model, rewritten in the current format
    d = tmp_path / "old"
    d.mkdir()
    shutil.copy(DEFAULT_DDPG_MODEL / "actor.pt", d / "actor.pt")
    (d / "meta.json").write_text(V1_META.read_text())
    old = load_meta(d)
    assert old == shipped and old.config == MODEL_PI and old.eval == v1["eval"]
    # a Table II training of that format (the TD critic, no option of the model-based learner)
    td = {**v1, "repair": "promote", "order": "index", "warm_start": None}
    td["table_ii"] = {k: v for k, v in v1["table_ii"].items() if k in ("net_arch", "learning_rate")}
    conv = from_v1(td)
    assert conv["learner"] == "ddpg"
    cfg = config_from_dict(conv["learner"], conv["config"])
    assert cfg == TABLE_II.replace(repair="promote")


def test_plan_with_a_model_for_another_scenario_names_the_fields_and_the_fix(tmp_path, capsys):
    scen = tmp_path / "n15.toml"
    scen.write_text("[fleet]\nn_uavs = 15\n\n[service]\nc_energy = 0.5\n")
    out = tmp_path / "plan.json"
    assert main(["plan", "--policy", "ddpg", "--scenario", str(scen), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "trained for another scenario" in err
    assert "fleet.n_uavs 17 != 15" in err and "service.c_energy 0.1 != 0.5" in err
    assert f"uav-twin train --preset model-pi --scenario {scen} --out DIR" in err and "--model DIR" in err
    assert not out.exists()
    # the reward section shapes training only: a different reward is the same scenario to plan for
    same = tmp_path / "reward.toml"
    same.write_text("[reward]\nenergy_weight = 0.0\nc1 = 2.0\n")
    assert main(["plan", "--policy", "ddpg", "--scenario", str(same), "--out", str(out)]) == 0


def test_resuming_with_other_learner_options_is_refused(tmp_path, capsys):
    mp = tmp_path / "m3.json"
    synthetic_mapping(3).save(mp)
    out = tmp_path / "model"
    args = ["train", "--mapping", str(mp), "--uavs", "3", "--episodes", "8", "--n-envs", "8",
            "--gradient-steps", "1", "--learning-starts", "1", "--eval-every", "8", "--quiet",
            "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert state["learner"] == "ddpg" and state["config"]["n_envs"] == 8
    capsys.readouterr()
    assert main([*args, "--preact-l2", "0.5"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "other options (preact_l2)" in err and "another --out" in err
