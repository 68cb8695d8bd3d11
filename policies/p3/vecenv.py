""":class:`P3Batch` as a stable-baselines3 VecEnv, with the small typed API the learners read.

Lockstep episodes (all ``n_envs`` days start and end together), auto-reset, rewards scaled by
``reward_scale``.  Besides SB3's interface a learner may read :attr:`P3VecEnv.problem`,
:attr:`~P3VecEnv.repair_mode`, :attr:`~P3VecEnv.order`, :attr:`~P3VecEnv.reward_scale`,
:attr:`~P3VecEnv.hour` (the hour the next actions act in) and :attr:`~P3VecEnv.kept_day`, the
best feasible day any episode has flown (:class:`KeptDay`; a checkpoint may set it back).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.p3.env import P3Batch, Repair, level_to_action


@dataclass(frozen=True)
class KeptDay:
    """A day flown by the training episodes, kept for its objective."""

    objective: float  # the evaluator's objective: served users + C x (harvest - consumption)
    obs: NDArray[np.float32]  # [T, 2N + 1] the state each hour's action was chosen in
    centres: NDArray[np.float32]  # [T, N] the applied levels' centres in the agent's slots


class LockstepVecEnv(VecEnv):
    """What every lockstep VecEnv here shares: one object answers for all its rows (attributes,
    methods, seeds), nothing to close, no wrappers."""

    def close(self) -> None:
        return None

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name)] * len(self._idx(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list[Any]:
        return [getattr(self, method_name)(*args, **kwargs)] * len(self._idx(indices))

    def env_is_wrapped(self, wrapper_class: Any, indices: Any = None) -> list[bool]:
        return [False] * len(self._idx(indices))

    def seed(self, seed: int | None = None) -> list[int | None]:
        return [seed] * self.num_envs

    def _idx(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)


class P3VecEnv(LockstepVecEnv):
    """:class:`P3Batch` as an SB3 VecEnv; ``infos[i]["applied_action"]`` is the level centre the
    env applied (after any repair), ``infos[i]["episode"]`` the unscaled return of an ended day,
    :attr:`last_returns` the returns of the days that just ended."""

    def __init__(
        self,
        problem: P3Problem,
        n_envs: int,
        *,
        repair: Repair = "none",
        reward_scale: float = 0.01,
        order: str = "index",
        start: str = "fixed",
        seed: int | None = None,
    ):
        N, T = problem.n_uavs, problem.n_hours
        obs_space = spaces.Box(0.0, 1.0, shape=(2 * N + 1,), dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, shape=(N,), dtype=np.float32)
        self.render_mode = None
        super().__init__(n_envs, obs_space, act_space)
        self._batch = P3Batch(problem, n_envs, repair=repair, order=order, start=start, seed=seed)
        self.reward_scale = float(reward_scale)
        self.kept_day: KeptDay | None = None
        self.last_returns: NDArray[np.float64] = np.zeros(0)
        self._ret = np.zeros(n_envs)
        self._actions: NDArray[np.float32] | None = None
        self._day_obs = np.zeros((T, n_envs, 2 * N + 1), dtype=np.float32)
        self._day_act = np.zeros((T, n_envs, N), dtype=np.float32)
        self._day_obj = np.zeros(n_envs)
        self._day_ok = np.ones(n_envs, dtype=bool)
        self._obs = self._batch.obs()  # the last observation returned

    @property
    def problem(self) -> P3Problem:
        return self._batch.problem

    @property
    def repair_mode(self) -> str:
        """The repair every step applies (a name of ``policies.p3.env.REPAIR_MODES``)."""
        return self._batch.repair_mode

    @property
    def order(self) -> str:
        """The UAV order of the state and action slots ('index' or 'battery')."""
        return self._batch.order

    @property
    def hour(self) -> int:
        """The hour of the day the next actions act in (0 right after a reset)."""
        return int(self._batch.t)

    def reset(self) -> NDArray[np.float32]:
        self._ret[:] = 0.0
        self._day_obj[:] = 0.0
        self._day_ok[:] = True
        self._obs = self._batch.reset()
        return self._obs

    def _keep_best_day(self) -> None:
        """Keep the best feasible day of the episodes that just ended (the evaluator's objective,
        every hour's C3.1 / C3.2 checked)."""
        v = np.where(self._day_ok, self._day_obj, -np.inf)
        i = int(np.argmax(v))
        if np.isfinite(v[i]) and (self.kept_day is None or v[i] > self.kept_day.objective + 1e-6):
            self.kept_day = KeptDay(float(v[i]), self._day_obs[:, i].copy(), self._day_act[:, i].copy())

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_], list[dict]]:
        t = self._batch.t
        self._day_obs[t] = self._obs  # the state these actions were chosen in
        obs, r, done, comps = self._batch.step(self._actions)
        self._ret += r
        dones = np.full(self.num_envs, bool(done))
        applied = level_to_action(comps["agent_levels"])
        self._day_act[t] = applied
        self._day_obj += comps["objective"]
        self._day_ok &= ~(comps["c31"] | comps["c32"])
        infos: list[dict[str, Any]] = [{"applied_action": applied[i]} for i in range(self.num_envs)]
        self.last_returns = np.zeros(0)
        if done:
            self._keep_best_day()
            self.last_returns = self._ret.copy()
            for i in range(self.num_envs):
                infos[i]["terminal_observation"] = obs[i]
                infos[i]["episode"] = {"r": float(self._ret[i]), "l": self.problem.n_hours}
            obs = self.reset()
        self._obs = obs
        return obs, (r * self.reward_scale).astype(np.float32), dones, infos
