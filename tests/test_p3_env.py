"""P3 environment (policies.p3): API, determinism, discretisation, each reward term."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from uav_twin.policies.common import make_problem, synthetic_mapping
from uav_twin.policies.p3 import P3Batch, P3Env, action_to_levels, observe, repair_levels
from uav_twin.twin.model.physics import CHARGE, GROUND, SERVE
from uav_twin.twin.model.scenario import Scenario

PROFILE = (0, 0, 0, 0, 0, 1, 2, 2, 2, 2, 2, 2, 2, 2, 2, 2, 2, 2, 1, 1, 1, 0, 0, 0)


@pytest.fixture(scope="module")
def problem():
    s = Scenario().override(**{"fleet.n_uavs": 4, "reward.c1": 2.0, "reward.c2": 3.0})
    return make_problem(s, synthetic_mapping(4, PROFILE))


def test_check_env(problem):
    env = P3Env(problem)
    check_env(env, skip_render_check=True)
    sb3_check_env(P3Env(problem), warn=True)
    assert env.observation_space.shape == (2 * 4 + 1,)
    assert env.action_space.shape == (4,)


def test_determinism_and_batch_equals_single(problem):
    rng = np.random.default_rng(7)
    acts = rng.uniform(-1, 1, size=(24, 4)).astype(np.float32)

    def run() -> tuple[list, list]:
        env = P3Env(problem)
        obs, _ = env.reset(seed=3)
        o, r = [obs], []
        for t in range(24):
            obs, rew, term, trunc, _ = env.step(acts[t])
            o.append(obs)
            r.append(rew)
            assert term == (t == 23) and not trunc
        return o, r

    o1, r1 = run()
    o2, r2 = run()
    assert np.array_equal(np.array(o1), np.array(o2)) and r1 == r2
    batch = P3Batch(problem, 3)
    batch.reset()
    tot = np.zeros(3)
    for t in range(24):
        _, r, _, _ = batch.step(np.repeat(acts[t][None], 3, axis=0))
        tot += r
    assert np.allclose(tot, sum(r1))


def test_discretisation_boundaries():
    x = np.array([-1.0, -0.34, -1 / 3 - 1e-9, -1 / 3, 0.0, 1 / 3 - 1e-9, 1 / 3, 0.5, 1.0, -5.0, 5.0])
    assert action_to_levels(x).tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2, 0, 2]


def test_observation_is_normalised(problem):
    e = np.array([600.0, 300.0, 0.0, 150.0])
    prev = np.array([GROUND, SERVE, CHARGE, SERVE])
    obs = observe(problem, e, prev, 6)
    assert np.allclose(obs, [1.0, 0.5, 0.0, 0.25, 0.0, 300 / 1400, 1.0, 300 / 1400, 6 / 24], atol=1e-6)


def _at(problem, t, e, prev):
    b = P3Batch(problem, 1)
    b.t = t
    b.e = np.asarray(e, dtype=float)[None]
    b.prev = np.asarray(prev)[None]
    return b


def test_r2_served_and_no_c3_penalty(problem):
    t = 9  # 2 needed; charging does not pay? (pays from the physics)
    b = _at(problem, t, [600] * 4, [CHARGE] * 4)
    r, c = b.step_levels(np.array([[SERVE, SERVE, CHARGE, CHARGE]]))
    assert c["r1"][0] == 0.0
    assert c["r2"][0] == problem.served[t, 2]
    pays = problem.pays[t]
    assert pays
    assert c["r3"][0] == pytest.approx(3.0 * 2)  # c2 x 2 charging
    assert r[0] == pytest.approx(c["r1"][0] + c["r2"][0] + c["r3"][0])


def test_r1_c32_penalty(problem):
    t = 9
    b = _at(problem, t, [600] * 4, [CHARGE] * 4)
    _, c = b.step_levels(np.array([[SERVE, CHARGE, CHARGE, CHARGE]]))
    assert problem.served[t, 1] < 0.85 * problem.total[t]
    assert c["r1"][0] == problem.scenario.reward.p_c2 and c["c32"][0] and not c["c31"][0]


def test_r1_c31_penalty_and_r3_landing(problem):
    t = 2  # night: landing beats charging
    assert not problem.pays[t]
    b = _at(problem, t, [100.0, 600, 600, 600], [GROUND] * 4)
    _, c = b.step_levels(np.array([[CHARGE, GROUND, GROUND, GROUND]]))  # 100 Wh cannot hold H_Chg an hour
    assert c["c31"][0]
    assert c["r1"][0] == problem.scenario.reward.p_c1  # no users at 02:00: C3.2 holds
    assert c["r3"][0] == pytest.approx(2.0 * 3)  # c1 x 3 on the ground


def test_r2_zero_when_over_provisioned(problem):
    t = 18
    full = int(problem.full_serving[t])
    assert 0 < full < 4
    b = _at(problem, t, [600] * 4, [GROUND] * 4)
    _, c = b.step_levels(np.array([[SERVE] * (full + 1) + [GROUND] * (3 - full)]))
    assert c["r2"][0] == 0.0 and c["r1"][0] == 0.0
    b = _at(problem, t, [600] * 4, [GROUND] * 4)
    _, c = b.step_levels(np.array([[SERVE] * full + [GROUND] * (4 - full)]))
    assert c["r2"][0] == problem.total[t]


def test_energy_weight_adds_true_energy_term():
    s = Scenario().override(**{"fleet.n_uavs": 4, "reward.energy_weight": 1.0, "reward.c1": 0.0})
    p = make_problem(s, synthetic_mapping(4, PROFILE))
    b = _at(p, 2, [600] * 4, [GROUND] * 4)
    _, c = b.step_levels(np.array([[CHARGE, GROUND, GROUND, GROUND]]))
    used = p.table.used_wh[2, GROUND, CHARGE]
    assert c["r3"][0] == pytest.approx(-p.c_energy * used)


def test_repair_meets_floor_and_affordability(problem):
    t = 9
    e = np.array([600.0, 20.0, 600.0, 600.0])
    prev = np.array([CHARGE] * 4)
    lv = repair_levels(problem, t, prev, e, np.array([CHARGE, CHARGE, GROUND, GROUND]))
    assert (lv == SERVE).sum() == problem.min_serving[t]
    assert lv[1] != SERVE  # 20 Wh cannot serve an hour
    b = _at(problem, t, e, prev)
    b.repair = True
    _, c = b.step_levels(np.array([[CHARGE, CHARGE, GROUND, GROUND]]))
    assert not c["c32"][0]


def test_promote_repair_serves_beyond_floor_when_it_pays():
    """repair='promote' (not the paper): extra servers while marginal users beat C x energy."""
    mapping = synthetic_mapping(4, PROFILE)
    t = 17  # late afternoon: the evening floors need one server, so the fleet can spare more
    e = np.array([600.0, 600.0, 600.0, 600.0])
    prev = np.array([CHARGE] * 4)
    asked = np.array([CHARGE, CHARGE, CHARGE, CHARGE])
    free = make_problem(Scenario().override(**{"fleet.n_uavs": 4, "service.c_energy": 0.0}), mapping)
    k, full = int(free.min_serving[t]), int(free.full_serving[t])
    cap = 4 if full < 0 else full
    assert 0 < k < cap
    floor_only = repair_levels(free, t, prev, e, asked)
    assert (floor_only == SERVE).sum() == k
    lv = repair_levels(free, t, prev, e, asked, promote="marginal")
    assert (lv == SERVE).sum() == cap  # energy is free: serve up to 100 % service, never beyond
    veto = repair_levels(free, t, prev, e, np.array([CHARGE, GROUND, GROUND, GROUND]), promote="marginal")
    assert (veto == SERVE).sum() == k  # landing vetoes the promotion (UAV 0 already serves)
    dear = make_problem(Scenario().override(**{"fleet.n_uavs": 4, "service.c_energy": 100.0}), mapping)
    lv = repair_levels(dear, t, prev, e, asked, promote="marginal")
    assert (lv == SERVE).sum() == int(dear.min_serving[t])  # energy too dear: the floor only
    # a promotion that leaves the greedy baseline unable to finish the day is refused
    tight = repair_levels(free, 9, prev, e, asked, promote="marginal")
    assert (tight == SERVE).sum() == int(free.min_serving[9])
    b = P3Batch(free, 2, repair="promote")
    assert b.repair and b.repair_mode == "promote"
    with pytest.raises(ValueError):
        P3Batch(free, 1, repair="bogus")


def test_battery_order_lists_fullest_first_and_maps_actions_back(problem):
    b = P3Batch(problem, 2, order="battery")
    b.reset()
    b.t = 9
    b.e = np.array([[100.0, 400.0, 250.0, 400.0], [50.0, 60.0, 70.0, 80.0]])
    b.prev = np.array([[GROUND, SERVE, CHARGE, CHARGE], [GROUND, GROUND, GROUND, GROUND]])
    obs = b.obs()
    # fullest first; the exact tie (UAVs 1 and 3 at 400 Wh) goes to the higher level (charge, UAV 3)
    assert b.slots().tolist() == [[3, 1, 2, 0], [3, 2, 1, 0]]
    assert np.allclose(obs[0, :4] * problem.table.capacity_wh, [400, 400, 250, 100])
    assert np.allclose(obs[0, 4:8], [1.0, 300 / 1400, 1.0, 0.0])
    assert np.all(np.diff(obs[1, :4]) <= 0)
    agent = np.array([[SERVE, GROUND, CHARGE, GROUND], [SERVE, SERVE, GROUND, CHARGE]])
    per_uav = b.to_uav_order(agent)
    assert per_uav.tolist() == [[GROUND, GROUND, CHARGE, SERVE], [CHARGE, GROUND, SERVE, SERVE]]
    _, comps = b.step_agent_levels(agent)
    assert np.array_equal(comps["levels"], per_uav)
    assert np.array_equal(comps["agent_levels"], agent)  # no repair: applied as asked


def test_battery_order_is_the_same_mdp(problem):
    """A policy acting by rank earns the same rewards under both orders (the UAVs are identical)."""
    from uav_twin.policies.p3.env import rank_uavs

    rng = np.random.default_rng(3)
    a = P3Batch(problem, 4, order="battery")
    i = P3Batch(problem, 4, order="index")
    a.reset()
    i.reset()
    tot_a, tot_i = np.zeros(4), np.zeros(4)
    for _ in range(problem.n_hours):
        by_rank = rng.integers(0, 3, size=(4, problem.n_uavs))
        # the same decision for the index env: slot j's level goes to the j-th fullest UAV
        r_a, _ = a.step_agent_levels(by_rank)
        perm = rank_uavs(i.e, i.prev)
        lv = np.empty_like(by_rank)
        np.put_along_axis(lv, perm, by_rank, axis=1)
        r_i, _ = i.step_levels(lv)
        tot_a += r_a
        tot_i += r_i
    assert np.allclose(tot_a, tot_i)
    assert np.allclose(np.sort(a.e, axis=1), np.sort(i.e, axis=1))


def test_bad_order_is_refused(problem):
    with pytest.raises(ValueError, match="order must be one of"):
        P3Batch(problem, 1, order="alphabetical")


def test_target_snapping_matches_the_env_discretisation():
    """The DDPG target's level centres (torch) are exactly the env's rounding, boundaries included."""
    import torch as th

    from uav_twin.policies.ddpg.agent import snap_to_level_centres
    from uav_twin.policies.p3.env import level_to_action

    x = np.concatenate([np.linspace(-1.2, 1.2, 4801), [-1 / 3, 1 / 3, -1 / 3 - 1e-7, 1 / 3 - 1e-7]])
    x = x.astype(np.float32)
    got = snap_to_level_centres(th.as_tensor(x)).numpy()
    want = level_to_action(action_to_levels(x))
    assert np.array_equal(got, want)
    assert np.allclose(np.unique(got), [-2 / 3, 0.0, 2 / 3])


def test_repair_lands_servers_in_an_hour_without_users(problem):
    """Serving where nobody is to be served only spends energy: the repair lands those UAVs."""
    empty = [t for t in range(problem.n_hours) if problem.total[t] <= 0]
    busy = [t for t in range(problem.n_hours) if problem.total[t] > 0]
    assert empty and busy
    e = np.full(4, 600.0)
    prev = np.array([GROUND, SERVE, CHARGE, GROUND])
    for t in empty:
        lv = repair_levels(problem, t, prev, e, np.full(4, SERVE))
        assert not (lv == SERVE).any()
    for t in busy:  # users: serving beyond the floor is the actor's choice and is kept
        lv = repair_levels(problem, t, prev, e, np.full(4, SERVE))
        assert (lv == SERVE).all()


def test_repair_charges_a_lander_only_where_its_battery_gains(problem):
    """In a paying hour, landing becomes charging only for a UAV that ends the hour fuller by
    charging (the harvest is clipped at a full battery, so a full one stays on the ground)."""
    tab = problem.table
    t = int(np.argmax(tab.harvest_wh[:, GROUND, CHARGE] - tab.used_wh[:, GROUND, CHARGE]))
    assert problem.pays[t]
    cap = float(problem.scenario.battery.capacity_wh)
    e = np.array([cap, 0.5 * cap, cap, 0.5 * cap])
    prev = np.array([GROUND] * 4)
    k = int(problem.min_serving[t])
    lv = repair_levels(problem, t, prev, e, np.array([SERVE] * k + [GROUND] * (4 - k)))
    e_end = {a: tab.step(np.full(4, t), prev, np.full(4, a), e)[0] for a in (GROUND, CHARGE)}
    gains = e_end[CHARGE] > e_end[GROUND] + 1e-9
    assert gains[1] and not gains[0]  # half full gains from charging, a full battery cannot
    rest = np.arange(k, 4)
    assert (lv[rest] == np.where(gains[rest], CHARGE, GROUND)).all(), (lv, gains)
