"""Gymnasium environment of the paper's P2 DDPG (Sec. IV-A, after Zhang et al. 2021).

State: the M serving UAVs' horizontal positions, scaled to [-1, 1] by half the area side.
Action: in [-1, 1]^(2M); UAV i moves by ``d_max_m * a_i`` (a_i rescaled to unit length when
longer, so no UAV moves more than ``d_max_m`` per step), clipped to the area.
Reward: the number of users served after the move (by :func:`twin.model.radio.associate`), times
``reward_scale`` (default 1 / users, so rewards are service rates; the arg-max is the same).
Episodes last ``max_steps`` steps and start from uniformly random positions (or ``start``).
The best placement seen so far is kept in ``best_positions`` / ``best_served``.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from uav_twin.twin.model.radio import RadioModel, associate


class PlacementEnv(gym.Env):
    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(
        self,
        users: NDArray[np.float64],
        n_uavs: int,
        model: RadioModel,
        *,
        d_max_m: float = 100.0,
        max_steps: int = 24,
        reward_scale: float | None = None,
        start: NDArray[np.float64] | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__()
        if n_uavs < 1:
            raise ValueError("PlacementEnv needs at least one UAV")
        self.users = np.asarray(users, dtype=float).reshape(-1, 2)
        self.M = int(n_uavs)
        self.model = model
        self.d_max = float(d_max_m)
        self.max_steps = int(max_steps)
        self.scale = float(reward_scale if reward_scale is not None else 1.0 / max(1, len(self.users)))
        self.start = None if start is None else np.asarray(start, dtype=float).reshape(self.M, 2)
        self.half = model.half_area_m
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(2 * self.M,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2 * self.M,), dtype=np.float32)
        self.pos = np.zeros((self.M, 2))
        self.steps = 0
        self.best_served = -1
        self.best_positions = np.zeros((self.M, 2))
        self.evaluations = 0
        self.reset(seed=seed)

    def _obs(self) -> NDArray[np.float32]:
        return (self.pos / self.half).astype(np.float32).ravel()

    def _served(self) -> int:
        n = int(associate(self.users, self.pos, self.model).served)
        self.evaluations += 1
        if n > self.best_served:
            self.best_served, self.best_positions = n, self.pos.copy()
        return n

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self.start is not None:
            self.pos = self.start.copy()
        else:
            self.pos = self.np_random.uniform(-self.half, self.half, size=(self.M, 2))
        self.steps = 0
        n = self._served()
        return self._obs(), {"served": n}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=float).reshape(self.M, 2), -1.0, 1.0)
        norm = np.linalg.norm(a, axis=1, keepdims=True)
        a = np.where(norm > 1.0, a / np.maximum(norm, 1e-12), a)
        self.pos = np.clip(self.pos + self.d_max * a, -self.half, self.half)
        self.steps += 1
        n = self._served()
        truncated = self.steps >= self.max_steps
        return self._obs(), n * self.scale, False, truncated, {"served": n}
