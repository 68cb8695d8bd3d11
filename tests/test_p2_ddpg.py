"""P2: the paper's DDPG placement on the gymnasium environment (a few hundred steps only)."""

from __future__ import annotations

import numpy as np
import torch
from gymnasium.utils.env_checker import check_env

from uav_twin.policies.p2.ddpg import ddpg_place
from uav_twin.policies.p2.env import PlacementEnv
from uav_twin.policies.p2.placement import greedy_curve, upper_bound
from uav_twin.policies.p2.users import hour_users
from uav_twin.twin.model.radio import RadioModel, associate
from uav_twin.twin.model.scenario import Scenario

torch.set_num_threads(1)
S = Scenario()
MODEL = RadioModel.from_scenario(S)


def test_env_follows_the_gymnasium_api_and_moves_at_most_d_max():
    users = hour_users(S, 6)
    env = PlacementEnv(users, 2, MODEL, d_max_m=50.0, max_steps=5, seed=0)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=1)
    before = env.pos.copy()
    obs, r, _, _, info = env.step(np.ones(4, dtype=np.float32))
    step = np.linalg.norm(env.pos - before, axis=1)
    assert (step <= 50.0 + 1e-9).all()
    assert info["served"] == int(associate(users, env.pos, MODEL).served)
    assert np.isclose(r, info["served"] / len(users))
    assert (np.abs(obs) <= 1.0).all()


def test_ddpg_places_uavs_and_the_default_optimiser_is_not_worse():
    users = hour_users(S, 6)
    P, n, evals = ddpg_place(users, 2, MODEL, steps=300, seed=0)
    assert P.shape == (2, 2) and (np.abs(P) <= MODEL.half_area_m).all()
    assert n == int(associate(users, P, MODEL).served) and 0 <= n <= upper_bound(users, 2, MODEL)
    assert evals >= 300
    assert greedy_curve(users, 2, MODEL).served[2] >= n
