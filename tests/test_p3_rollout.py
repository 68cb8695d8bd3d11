"""Exact policy returns on the hourly model, the advantage critic's targets and the repair pull."""

from __future__ import annotations

import numpy as np
import pytest

from uav_twin.cli import main
from uav_twin.policies.common import make_problem, synthetic_mapping
from uav_twin.policies.common.config import ConfigError
from uav_twin.policies.mbpi import MBPIConfig
from uav_twin.policies.mbpi.agent import ModelBasedPI
from uav_twin.policies.p3 import P3Batch
from uav_twin.policies.p3.day import policy_returns
from uav_twin.policies.p3.env import action_to_levels, level_to_action, observe, repair_levels, state_from_obs
from uav_twin.policies.p3.vecenv import KeptDay, P3VecEnv
from uav_twin.policies.rollout import joint_moves
from uav_twin.twin.model.scenario import Scenario

PROFILE = (0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0)
# the model-based learner with every option of its own off and Table II's noise: each test turns on one
OFF = MBPIConfig(
    noise_var=1.5, noise_var_min=0.2, preact_l2=0.0, preact_margin=0.0, critic_target="td",
    refresh_every=2000, actor_share=1.0, repair_pull=0.0, explore_eps=0.0, sil_weight=0.0,
    explore_return=0.0, gradient_steps=1, learning_starts=0, buffer_size=1000,
)  # fmt: skip


def _agent(env: P3VecEnv, seed: int = 0, **options) -> ModelBasedPI:
    return ModelBasedPI.from_config(env, OFF.replace(**options), seed=seed)


def _problem(n: int = 3):
    return make_problem(Scenario().override(**{"fleet.n_uavs": n}), synthetic_mapping(n, PROFILE))


def _visited(problem, n_envs: int = 8, seed: int = 0, order: str = "battery") -> np.ndarray:
    """Observations of random repaired days, every hour 0..T-1 (rows hour-major)."""
    rng = np.random.default_rng(seed)
    b = P3Batch(problem, n_envs, repair="floor", order=order)
    obs = [b.reset()]
    for _ in range(problem.n_hours - 1):
        obs.append(b.step(rng.uniform(-1, 1, (n_envs, problem.n_uavs)))[0])
    return np.concatenate(obs)


def _linear_policy(n: int, seed: int = 1):
    w = np.random.default_rng(seed).normal(size=(2 * n + 1, n))

    def act(o: np.ndarray) -> np.ndarray:
        return np.tanh(o @ w - 0.5)

    return act


def test_state_from_obs_inverts_observe():
    p = _problem(4)
    rng = np.random.default_rng(3)
    e = rng.uniform(0, p.table.capacity_wh, (50, 4))
    lv = rng.integers(0, 3, (50, 4))
    t = rng.integers(0, 25, 50)
    e2, lv2, t2 = state_from_obs(p, observe(p, e, lv, t))
    assert np.allclose(e2, e, rtol=0, atol=1e-4 * p.table.capacity_wh)
    assert np.array_equal(lv2, lv) and np.array_equal(t2, t)


@pytest.mark.parametrize("order", ["index", "battery"])
def test_policy_returns_equal_one_row_rollouts(order):
    """Rows of mixed hours, run together, give each row's own discounted day-end return."""
    p = _problem(3)
    act = _linear_policy(3)
    obs = _visited(p, 4, order=order)[::5]
    got = policy_returns(p, obs, act, gamma=0.97, reward_scale=0.01, repair="floor", order=order)
    e, lv, t = state_from_obs(p, obs)
    for i in range(len(obs)):
        b = P3Batch(p, 1, repair="floor", order=order)
        b.e, b.prev, b.t = e[i : i + 1].copy(), lv[i : i + 1].copy(), int(t[i])
        want, g = 0.0, 1.0
        while b.t < p.n_hours:
            _, r, _, _ = b.step(act(b.obs()))
            want += g * 0.01 * float(r[0])
            g *= 0.97
        assert got[i] == pytest.approx(want, rel=1e-9, abs=1e-9)
    end = observe(p, e[:1], lv[:1], p.n_hours)  # the terminal state: nothing left to earn
    assert policy_returns(p, end, act, gamma=0.97, reward_scale=0.01, repair="floor", order=order)[0] == 0.0


def test_advantage_targets_are_the_actors_exact_advantages(tmp_path):
    """rollout-adv stores r + gamma (1 - done) V(s') - V(s) of the current actor for every buffer row."""
    import torch as th

    p = _problem(3)
    env = P3VecEnv(p, 2, repair="floor", order="battery")
    model = _agent(env, buffer_size=2000, critic_target="rollout-adv", refresh_every=10**9, repair_pull=1.0,
                   learning_starts=1)  # fmt: skip
    model.learn(total_timesteps=2 * 24 * 3)
    rb = model.replay_buffer
    assert rb.pos == 72 and model._adv_pos == rb.pos  # every stored row has its target
    model._adv_age = 10**9  # next batch: re-run every row under the actor as it is now
    data, tgt = model._adv_batch(16)
    assert tgt.shape == (16, 1) and data.actions.shape == (16, 3)

    def act(o: np.ndarray) -> np.ndarray:
        with th.no_grad():
            return model.actor(th.as_tensor(o)).numpy()

    o = rb.observations[: rb.pos].reshape(-1, 7)
    o2 = rb.next_observations[: rb.pos].reshape(-1, 7)
    r = rb.rewards[: rb.pos].reshape(-1)
    d = rb.dones[: rb.pos].reshape(-1)
    kw = {"gamma": 0.99, "reward_scale": 0.01, "repair": "floor", "order": "battery"}
    want = r + 0.99 * (1 - d) * policy_returns(p, o2, act, **kw) - policy_returns(p, o, act, **kw)
    assert np.allclose(model._adv[: rb.pos].reshape(-1), want, atol=1e-5)
    assert d.sum() == 2 * 3  # 3 days of 2 envs ended: V(s') = 0 there
    # the critic's target at terminal rows is the last reward minus V(s)
    last = np.flatnonzero(d)
    assert np.allclose(want[last], r[last] - policy_returns(p, o[last], act, **kw), atol=1e-6)
    # a saved and re-loaded agent (train's checkpoint) keeps its mode and recomputes every target
    model.save(tmp_path / "m.zip")
    back = ModelBasedPI.load(tmp_path / "m.zip", env=env, device="cpu")
    assert back.config.critic_target == "rollout-adv" and back.config.repair_pull == 1.0
    assert back._adv is None and back._adv_pos == 0 and back._adv_age == 0


def test_repair_pull_marks_exactly_the_overridden_slots():
    p = _problem(3)
    env = P3VecEnv(p, 2, repair="floor", order="battery")
    model = _agent(env, repair_pull=1.0)
    import torch as th

    obs = _visited(p, 6)
    x = np.full((len(obs), 3), 2 / 3, dtype=np.float32)  # "all charge": the floor repair promotes servers
    tgt, mask = model._repaired_centres(th.as_tensor(obs), th.as_tensor(x))
    e, lv, t = state_from_obs(p, obs)
    asked = action_to_levels(x)
    for i in range(len(obs)):
        if t[i] >= p.n_hours:
            continue
        rep = repair_levels(p, int(t[i]), lv[i], e[i], asked[i])
        assert np.allclose(tgt[i].numpy(), level_to_action(rep))
        assert np.array_equal(mask[i].numpy().astype(bool), rep != asked[i])
    floor_rows = p.min_serving[t.clip(max=p.n_hours - 1)] > 0
    assert mask.numpy()[floor_rows].sum() > 0  # the promoted servers are pulled


def test_train_cli_advantage_critic_then_plan(tmp_path):
    from uav_twin.policies.actor.model import load_actor
    from uav_twin.policies.actor.plan import ddpg_schedule
    from uav_twin.twin.model.mapping import load_mapping

    mp = tmp_path / "m3.json"
    synthetic_mapping(3, PROFILE).save(mp)
    out = tmp_path / "model"
    args = ["train", "--mapping", str(mp), "--uavs", "3", "--episodes", "16", "--n-envs", "8",
            "--gradient-steps", "1", "--learning-starts", "1", "--eval-every", "16", "--preset", "model-pi",
            "--repair-pull", "2", "--preact-margin", "1.5", "--sil-weight", "0.5", "--seed", "1", "--quiet",
            "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    _, meta = load_actor(out)
    hp = meta.config
    assert meta.learner == "mbpi" and hp.critic_target == "rollout-adv" and hp.repair_pull == 2.0  # flag wins
    assert hp.noise_var == hp.noise_var_min == 0.05 and hp.actor_share == 0.1
    assert hp.explore_eps == 0.03 and hp.preact_l2 == 0.1 and hp.preact_margin == 1.5
    assert hp.sil_weight == 0.5
    assert hp.order == "battery" and hp.learning_rate == 1e-4 and hp.net_arch == (400, 400)
    problem = make_problem(Scenario().override(**{"fleet.n_uavs": 3}), load_mapping(mp))
    sched, info = ddpg_schedule(problem, out)
    assert sched.shape == (24, 3) and info["order"] == "battery"


@pytest.mark.parametrize(
    "flag,value",
    [
        ("--repair-pull", "-1"),
        ("--explore-eps", "1.5"),
        ("--preact-margin", "-0.5"),
        ("--sil-weight", "-1"),
        ("--explore-return", "2"),
    ],
)
def test_train_cli_rejects_bad_learner_flags(tmp_path, capsys, flag, value):
    assert (
        main(["train", "--preset", "model-pi", "--uavs", "3", flag, value, "--out", str(tmp_path / "m")]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and flag in err[0]
    assert not (tmp_path / "m").exists()


def test_actor_share_alternates_critic_fits_and_actor_moves():
    """rollout-adv with actor_share f: after each refresh only the critic learns, then the actor."""
    import torch as th

    p = _problem(3)
    env = P3VecEnv(p, 2, repair="floor", order="battery")
    model = _agent(env, buffer_size=2000, critic_target="rollout-adv", refresh_every=10, actor_share=0.3,
                   learning_starts=1)  # fmt: skip
    assert [model._critic_phase() for model._adv_age in range(1, 11)] == [True] * 7 + [False] * 3
    model.learn(total_timesteps=2 * 24)  # fills the buffer, no update yet
    before = [q.detach().clone() for q in model.actor.parameters()]
    model._adv_age = 10  # a refresh is due: the next 7 updates fit the critic only
    model.train(gradient_steps=7, batch_size=16)
    assert all(th.equal(a, b) for a, b in zip(before, model.actor.parameters(), strict=True))
    model.train(gradient_steps=3, batch_size=16)
    assert not all(th.equal(a, b) for a, b in zip(before, model.actor.parameters(), strict=True))
    td = _agent(env, actor_share=0.3)
    assert not any(td._critic_phase() for td._adv_age in range(20))  # td: the actor always learns


def test_explore_eps_switches_slots_to_their_other_levels():
    """explore_eps: about that share of slots move to another level's centre; 0 leaves SB3's action."""
    p = _problem(4)
    env = P3VecEnv(p, 64, repair="floor", order="battery")
    hp = {"noise_var": 1e-8, "noise_var_min": 1e-8, "explore_eps": 0.25}
    model = _agent(env, **hp)
    model._last_obs = env.reset()
    base = model.predict(model._last_obs, deterministic=True)[0]
    draws = [model._sample_action(0, model.action_noise, 64) for _ in range(20)]
    moved = np.stack([action_to_levels(a) != action_to_levels(base) for a, _ in draws])
    assert 0.2 < moved.mean() < 0.3
    for a, buf in draws:
        np.testing.assert_array_equal(a, buf)  # the buffer holds what the env is sent
        off = action_to_levels(a) != action_to_levels(base)
        np.testing.assert_allclose(a[off], level_to_action(action_to_levels(a[off])), atol=1e-6)
    plain = _agent(env, **{**hp, "explore_eps": 0.0})
    plain._last_obs = model._last_obs
    a0, _ = plain._sample_action(0, plain.action_noise, 64)
    np.testing.assert_allclose(a0, plain.predict(model._last_obs, deterministic=True)[0], atol=1e-3)
    with pytest.raises(ConfigError, match="explore_eps: expected a number in"):
        OFF.replace(explore_eps=1.5)


def test_preact_penalty_only_beyond_the_margin():
    import torch as th

    from uav_twin.policies.ddpg import TABLE_II
    from uav_twin.policies.ddpg.agent import preact_penalty

    pre = th.tensor([[0.5, -1.9, 3.0, -4.0]])
    assert preact_penalty(pre, 2.0).item() == pytest.approx((1.0**2 + 2.0**2) / 4)
    assert preact_penalty(pre, 0.0).item() == pytest.approx((0.25 + 3.61 + 9 + 16) / 4)
    assert preact_penalty(pre[:, :2], 2.0).item() == 0.0
    with pytest.raises(ConfigError, match="preact_margin"):
        TABLE_II.replace(preact_margin=-1)


def test_vecenv_keeps_the_best_feasible_day_as_the_evaluator_scores_it():
    from uav_twin.policies.greedy import greedy_levels, greedy_schedule

    p = _problem(4)  # N = 3 cannot hold this floor all day
    env = P3VecEnv(p, 3, repair="floor", order="battery")
    env.reset()
    rng = np.random.default_rng(0)
    for t in range(p.n_hours):  # env 0 flies greedy, the others random days
        b = env._batch  # white box: the state env 0 is in
        g = np.take_along_axis(greedy_levels(p, t, b.prev, b.e), b.slots(), axis=1)
        a = rng.uniform(-1, 1, (3, 4))
        a[0] = level_to_action(g[0])
        env.step_async(a.astype(np.float32))
        env.step_wait()
    best = env.kept_day
    g_obj = p.evaluate(greedy_schedule(p)).objective
    assert best is not None and best.objective >= g_obj - 1e-6
    assert best.obs.shape == (24, 9) and best.centres.shape == (24, 4)
    # the kept day's actions, flown again from the start, give back its objective
    b = P3Batch(p, 1, repair="floor", order="battery")
    b.reset()
    sched = np.zeros((24, 4), dtype=np.int64)
    for t in range(24):
        assert np.allclose(b.obs()[0], best.obs[t])
        _, comps = b.step_agent_levels(action_to_levels(best.centres[t])[None])
        sched[t] = comps["levels"][0]
    assert p.evaluate(sched).objective == pytest.approx(best.objective)


def test_self_imitation_pulls_the_actor_to_a_better_kept_day():
    import torch as th

    p = _problem(4)  # N = 3 cannot hold this floor all day
    env = P3VecEnv(p, 2, repair="floor", order="battery")
    model = _agent(env, buffer_size=2000, sil_weight=5.0, learning_rate=1e-3, learning_starts=1)
    model.learn(total_timesteps=2 * 24)
    assert env.kept_day is not None
    obs, act = env.kept_day.obs, env.kept_day.centres
    env.kept_day = KeptDay(1e9, obs, act)  # a day "better" than any: self-imitation stays on

    def dist() -> float:
        with th.no_grad():
            return float(((model.actor(th.as_tensor(obs)) - th.as_tensor(act)) ** 2).sum(dim=1).mean())

    d0 = dist()
    model.train(gradient_steps=150, batch_size=32)
    assert model._sil_on and dist() < 0.5 * d0
    env.kept_day = None  # no feasible day flown yet: no pull
    assert model._sil_loss() is None
    with pytest.raises(ConfigError, match="sil_weight"):
        OFF.replace(sil_weight=-1.0)


def test_checkpoint_keeps_the_self_imitation_day(tmp_path):
    from uav_twin.policies.actor.train import load_replay, save_replay

    p = _problem(4)
    env = P3VecEnv(p, 2, repair="floor", order="battery")
    model = _agent(env, buffer_size=500, sil_weight=1.0, learning_starts=1)
    model.learn(total_timesteps=2 * 24)
    rng = np.random.default_rng(0)
    env.kept_day = KeptDay(
        123.5, rng.random((24, 9)).astype(np.float32), rng.random((24, 4)).astype(np.float32)
    )
    save_replay(model, env, tmp_path / "replay.npz")
    env2 = P3VecEnv(p, 2, repair="floor", order="battery")
    model2 = _agent(env2, seed=1, buffer_size=500, sil_weight=1.0)
    load_replay(model2, env2, tmp_path / "replay.npz")
    assert env2.kept_day is not None and env2.kept_day.objective == pytest.approx(123.5)
    assert np.array_equal(env2.kept_day.obs, env.kept_day.obs)
    assert np.array_equal(env2.kept_day.centres, env.kept_day.centres)
    assert np.array_equal(model2.buffer.observations[:48], model.buffer.observations[:48])


def test_return_then_explore_flies_the_kept_day_then_one_move():
    """explore_return: an episode flies the kept day's actions up to its drawn hour, one joint
    move there, then the noise-free actor or the kept day; 0 leaves the noisy action alone."""
    import torch as th

    p = _problem(5)
    n = 16
    env = P3VecEnv(p, n, repair="floor", order="battery")
    hp = {"explore_return": 1.0, "explore_eps": 0.2}
    model = _agent(env, **hp)
    rng = np.random.default_rng(3)
    kept = level_to_action(rng.integers(0, 3, size=(24, 5)))
    env.kept_day = KeptDay(1e9, np.zeros((24, 11), np.float32), kept)  # leads the actor's own day
    model._last_obs = env.reset()
    flown = []
    for _ in range(24):
        a, buf = model._sample_action(0, model.action_noise, n)
        np.testing.assert_array_equal(a, buf)
        with th.no_grad():
            own = model.actor(th.as_tensor(model._last_obs)).numpy()
        flown.append((action_to_levels(a), action_to_levels(own)))
        model._last_obs = env.step(a)[0]
    plan = model._ret_plan
    assert plan[:, 0].all() and len(set(plan[:, 1])) > 1
    for i in range(n):
        h, follow = int(plan[i, 1]), bool(plan[i, 2])
        for t, (lv, own) in enumerate(flown):
            ref = action_to_levels(kept[t])
            if t < h or (t > h and follow):
                np.testing.assert_array_equal(lv[i], ref)
            elif t == h:
                assert tuple(lv[i]) in {tuple(c) for c in joint_moves(ref)[1:]}
            else:
                np.testing.assert_array_equal(lv[i], own[i])
    env.kept_day = None  # no kept day: the episodes start from the actor's own day
    model._ret_plan = None
    model._last_obs = env.reset()
    a, _ = model._sample_action(0, model.action_noise, n)
    with th.no_grad():
        own = action_to_levels(model.actor(th.as_tensor(model._last_obs)).numpy())
    at_h = model._ret_plan[:, 1] == 0
    assert (action_to_levels(a)[~at_h] == own[~at_h]).all()
    assert (action_to_levels(a)[at_h] != own[at_h]).any(axis=1).all()
    off = _agent(env, **{**hp, "explore_return": 0.0})
    off._last_obs = model._last_obs
    off._sample_action(0, off.action_noise, n)
    assert off._ret_plan is None
    with pytest.raises(ConfigError, match="explore_return"):
        OFF.replace(explore_return=1.5)
