"""The paper's P2 method: DDPG (stable-baselines3) on :class:`policies.p2.env.PlacementEnv`.

One agent per (hour, m).  The placement reported is the best one the agent visited, during
training or in a final deterministic episode (the paper reads the trained trajectory's
served users; keeping the best visited state can only help DDPG in the comparison).

Hyper-parameters: actor and critic 2 x 256 ReLU (the paper's P3 agent: 2 x 400; smaller here
for CPU time), Adam 1e-3, tau 0.005, gamma 0.99, batch 128, Gaussian action noise 0.3,
``d_max`` = 100 m per step, 24 steps per episode.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.p2.env import PlacementEnv
from uav_twin.policies.p2.placement import PlacementResult
from uav_twin.twin.model.radio import RadioModel


def ddpg_place(
    users: NDArray[np.float64],
    m: int,
    model: RadioModel,
    *,
    steps: int = 2000,
    seed: int = 0,
    d_max_m: float = 100.0,
    max_steps: int = 24,
) -> tuple[NDArray[np.float64], int, int]:
    """Train DDPG for ``steps`` env steps; (best placement [m, 2], its served users, evaluations)."""
    import torch
    from stable_baselines3 import DDPG
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.noise import NormalActionNoise

    torch.manual_seed(seed)
    env = PlacementEnv(users, m, model, d_max_m=d_max_m, max_steps=max_steps, seed=seed)
    noise = NormalActionNoise(mean=np.zeros(2 * m), sigma=0.3 * np.ones(2 * m))
    agent = DDPG(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=max(1000, steps),
        learning_starts=min(200, max(1, steps // 4)),
        batch_size=128,
        tau=0.005,
        gamma=0.99,
        action_noise=noise,
        policy_kwargs={"net_arch": [256, 256]},
        seed=seed,
        device="cpu",
        verbose=0,
    )
    agent.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default makes a temp folder
    agent.learn(total_timesteps=int(steps))
    obs, _ = env.reset()
    for _ in range(max_steps):
        act, _ = agent.predict(obs, deterministic=True)
        obs, _, term, trunc, _ = env.step(act)
        if term or trunc:
            break
    return env.best_positions.copy(), int(env.best_served), env.evaluations


def ddpg_curve(
    users: NDArray[np.float64], n_max: int, model: RadioModel, *, steps: int = 2000, seed: int = 0
) -> PlacementResult:
    """DDPG's curve m = 0..n_max (not forced monotone: each m is its own agent)."""
    out = PlacementResult(served=[0], positions=[np.zeros((0, 2))])
    for m in range(1, n_max + 1):
        P, n, ev = ddpg_place(users, m, model, steps=steps, seed=seed + m)
        out.served.append(n)
        out.positions.append(P)
        out.evaluations += ev
    return out
