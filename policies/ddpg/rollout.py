"""Exact policy returns on the known hourly model: the critic target of ``critic_target="rollout-adv"``.

P3's transition model is known and deterministic (``twin.physics.TransitionTable``), so the
return of a deterministic policy from any state is computable exactly by running the day out.
``policy_returns`` does that for a batch of states given as the agent's observations: all rows
advance hour by hour together (a row joins at its own hour), so one call costs at most T actor
forwards and T batched env steps, however mixed the rows' hours are.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.p3.env import P3Batch


def state_from_obs(
    problem: P3Problem, obs: NDArray[np.floating]
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    """Invert :func:`policies.p3.env.observe`: obs [B, 2N + 1] -> (battery Wh [B, N], level [B, N],
    hour [B]).  The level is the nearest of the scenario's heights; the hour is rounded."""
    N, T = problem.n_uavs, problem.n_hours
    obs = np.asarray(obs, dtype=np.float64)
    s = problem.scenario
    heights = np.asarray(s.heights, dtype=np.float64) / s.levels.charge
    e = obs[:, :N] * problem.table.capacity_wh
    lv = np.abs(obs[:, N : 2 * N, None] - heights[None, None, :]).argmin(axis=-1).astype(np.int64)
    t = np.rint(obs[:, 2 * N] * T).astype(np.int64)
    return e, lv, np.clip(t, 0, T)


def policy_returns(
    problem: P3Problem,
    obs: NDArray[np.floating],
    act: Callable[[NDArray[np.float32]], NDArray[np.floating]],
    *,
    gamma: float,
    reward_scale: float,
    repair: bool | str,
    order: str,
) -> NDArray[np.float64]:
    """Discounted, scaled return [B] of the policy ``act`` (obs [b, 2N + 1] -> actions in [-1, 1]
    [b, N]) from each state in ``obs`` to the end of the day (0 for rows at hour T)."""
    e, lv, t0 = state_from_obs(problem, obs)
    B, T = len(t0), problem.n_hours
    ret = np.zeros(B)
    if B == 0 or t0.min() >= T:
        return ret
    env = P3Batch(problem, 1, repair=repair, order=order)
    for tau in range(int(t0.min()), T):
        rows = np.flatnonzero(t0 <= tau)
        env.n_envs, env.t = len(rows), tau
        env.e, env.prev = e[rows], lv[rows]
        a = act(env.obs())
        _, r, _, _ = env.step(np.asarray(a, dtype=np.float64))
        ret[rows] += gamma ** (tau - t0[rows]) * reward_scale * r
        e[rows], lv[rows] = env.e, env.prev
    return ret


def actor_returns(
    problem: P3Problem,
    actor: Any,
    obs: NDArray[np.floating],
    *,
    gamma: float,
    reward_scale: float,
    repair: bool | str,
    order: str,
) -> NDArray[np.float64]:
    """:func:`policy_returns` of a torch actor (obs -> tanh actions), run without gradients."""
    import torch as th

    def act(o: NDArray[np.float32]) -> NDArray[np.floating]:
        return actor(th.as_tensor(o)).cpu().numpy()

    with th.no_grad():
        return policy_returns(
            problem, obs, act, gamma=gamma, reward_scale=reward_scale, repair=repair, order=order
        )
