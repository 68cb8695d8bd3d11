"""The greedy warm start (``warm_start="greedy"``, a stated option, not the paper)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.ddpg.agent import ClippedDDPG
from uav_twin.policies.greedy import greedy_levels
from uav_twin.policies.p3.env import P3Batch, level_to_action
from uav_twin.policies.p3.vecenv import P3VecEnv


def _demonstrations(
    model: ClippedDDPG, problem: P3Problem, env: P3VecEnv, episodes: int, eps: float, seed: int
):
    """Greedy days with each level replaced by a random one with probability ``eps``; their
    transitions go into the buffer; returns (states, greedy level centres) for cloning."""
    rng = np.random.default_rng(seed + 12345)
    n = env.num_envs
    batch = P3Batch(problem, n, repair=env.repair_mode, order=env.order)
    X, Y = [], []
    rb = model.buffer
    chosen = model.config.store_action == "chosen"
    for _ in range(max(1, episodes // n)):
        obs = batch.reset()
        for t in range(problem.n_hours):
            lv = np.take_along_axis(greedy_levels(problem, t, batch.prev, batch.e), batch.slots(), axis=1)
            noisy = np.where(rng.random(lv.shape) < eps, rng.integers(0, 3, lv.shape), lv)
            nxt, r, done, comps = batch.step(level_to_action(noisy))
            X.append(obs)
            Y.append(level_to_action(lv))
            infos: list[dict[str, Any]] = [{} for _ in range(n)]
            stored = level_to_action(noisy if chosen else comps["agent_levels"])
            rb.add(obs, nxt, stored, (r * env.reward_scale).astype(np.float32),
                   np.full(n, bool(done)), infos)  # fmt: skip
            obs = nxt
    return np.concatenate(X), np.concatenate(Y)


def warm_start_greedy(
    model: ClippedDDPG,
    problem: P3Problem,
    env: P3VecEnv,
    *,
    episodes: int = 320,
    eps: float = 0.15,
    bc_steps: int = 1500,
    critic_steps: int = 1000,
    seed: int = 0,
) -> dict[str, float]:
    """Warm start from the greedy baseline.

    1. Demonstrations: ``episodes`` noisy greedy days (each UAV's level replaced by a random one
       with probability ``eps``); their transitions (applied actions) go into the replay buffer.
    2. Behaviour cloning: the actor regresses the greedy level centres on the visited states
       (MSE, Adam 1e-3, batches of 512); the target actor is copied from it.
    3. Policy evaluation: ``critic_steps`` critic updates with the actor frozen.
    Then the learner (from its noise's start value) takes over.
    """
    t0 = time.perf_counter()
    X, Y = _demonstrations(model, problem, env, episodes, eps, seed)
    loss = clone_then_evaluate(
        model, X, Y, bc_steps=bc_steps, critic_steps=critic_steps, batch=512, seed=seed
    )
    return {
        "demo_transitions": float(X.shape[0]),
        "bc_loss": loss,
        "warm_s": time.perf_counter() - t0,
    }


def clone_then_evaluate(
    model: ClippedDDPG, X: Any, Y: Any, *, bc_steps: int, critic_steps: int, batch: int, seed: int
) -> float:
    """Behaviour cloning of the actor on states ``X`` -> actions ``Y`` (MSE, Adam 1e-3, ``batch``
    samples a step), the target actor copied from it, then ``critic_steps`` critic updates with the
    actor held still (on what the buffer holds).  Returns the last cloning loss."""
    import torch as th
    from stable_baselines3.common.logger import Logger

    Xa, Ya = th.as_tensor(X), th.as_tensor(Y)
    mu = model.actor.mu
    opt = th.optim.Adam(mu.parameters(), lr=1e-3)
    g = th.Generator().manual_seed(seed)
    loss = th.tensor(0.0)
    for _ in range(bc_steps):
        idx = th.randint(0, Xa.shape[0], (batch,), generator=g)
        loss = th.nn.functional.mse_loss(mu(Xa[idx]), Ya[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.actor_target.load_state_dict(model.actor.state_dict())
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.train_critic(critic_steps, model.batch_size)
    return float(loss.item())
