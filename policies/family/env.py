"""Domain randomisation over a :class:`~uav_twin.policies.family.spec.Family`: P3 days whose
scenario is drawn per episode, seen through the conditioned observation
(:mod:`policies.family.features`).

* :class:`FamilyDraws`: seeded draws of members as P3 problems (one P2 mapping for all; a fleet
  larger than its m keeps the others as spares, as ``make_problem`` does).
* :class:`FamilyEnv`: one day as a Gymnasium env; ``reset`` draws a member from the env's seeded
  ``np_random``.
* :class:`FamilyVecEnv`: ``n_envs`` days in lockstep as an SB3 VecEnv, each row its own member,
  drawn again at every reset (auto-reset at the end of the day); by default only members
  the greedy day flies feasibly (:class:`FamilyDraws` ``feasible_only``).

Actions have one value per slot (:attr:`Family.n_max`); a fleet smaller than that acts with its
first N slots and the others are ignored (the buffer's applied action there is 0).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem, make_problem
from uav_twin.policies.family.features import Conditioner, obs_dim
from uav_twin.policies.family.spec import Family
from uav_twin.policies.p3.env import P3Batch, Repair, level_to_action
from uav_twin.policies.p3.vecenv import LockstepVecEnv
from uav_twin.twin.model.mapping import ServiceMap

#: draws a feasible-only stream makes before it keeps a member the greedy day cannot fly
MAX_REDRAWS = 20


class FamilyDraws:
    """Seeded members of ``family`` as P3 problems, each starting from its drawn batteries.

    ``feasible_only``: a member whose greedy day (``policies.greedy``) breaks C3.1 / C3.2 is drawn
    again (up to :data:`MAX_REDRAWS` times): much of a wide family has no feasible day at all
    (a heavy airframe on a small panel never gains from charging), and such days teach only the
    penalties."""

    def __init__(
        self, family: Family, mapping: ServiceMap, seed: int | None = None, *, feasible_only: bool = False
    ):
        self.family, self.mapping = family, mapping
        self.rng = np.random.default_rng(seed)
        self.feasible_only = feasible_only

    def problem(self, rng: np.random.Generator | None = None) -> P3Problem:
        """The next member (from ``rng``, default this object's own seeded stream)."""
        from uav_twin.policies.greedy import greedy_schedule

        for _ in range(MAX_REDRAWS if self.feasible_only else 1):
            scenario, starts = self.family.draw(self.rng if rng is None else rng)
            p = make_problem(scenario, self.mapping).starting_from(starts)
            if not self.feasible_only or p.evaluate(greedy_schedule(p)).feasible:
                break
        return p


class _Row:
    """One row of the batch: its problem, its one-day P3 batch and its conditioner."""

    def __init__(self, problem: P3Problem, family: Family, repair: Repair, order: str):
        self.problem = problem
        self.batch = P3Batch(problem, 1, repair=repair, order=order)
        self.cond = Conditioner(family, problem)

    def obs(self) -> NDArray[np.float32]:
        return self.cond(self.batch.obs())[0]

    def step(self, action: NDArray, n_max: int) -> tuple[float, dict[str, Any]]:
        """(reward, components of row 0) for slot actions [n_max]; ``applied`` [n_max]."""
        N = self.problem.n_uavs
        _, r, _, comps = self.batch.step(np.asarray(action, dtype=np.float64)[None, :N])
        applied = np.zeros(n_max, dtype=np.float32)
        applied[:N] = level_to_action(comps["agent_levels"][0])
        info = {k: v[0] for k, v in comps.items()}
        info["applied"] = applied
        return float(r[0]), info


class FamilyEnv(gym.Env):
    """One P3 day of a member drawn at each reset, conditioned observation (Gymnasium API)."""

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(
        self, family: Family, mapping: ServiceMap, *, repair: Repair = "none", order: str = "battery"
    ):
        super().__init__()
        self.family, self.repair, self.order = family, repair, order
        self.draws = FamilyDraws(family, mapping)
        S = family.n_max
        self.observation_space = spaces.Box(0.0, 1.0, shape=(obs_dim(S),), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(S,), dtype=np.float32)
        self._row: _Row | None = None

    @property
    def problem(self) -> P3Problem:
        """The member of the current day."""
        if self._row is None:
            raise RuntimeError("call reset() first")
        return self._row.problem

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._row = _Row(self.draws.problem(self.np_random), self.family, self.repair, self.order)
        return self._row.obs(), {"n_uavs": self._row.problem.n_uavs}

    def step(self, action):
        if self._row is None:
            raise RuntimeError("call reset() first")
        r, info = self._row.step(action, self.family.n_max)
        done = self._row.batch.t >= self._row.problem.n_hours
        return self._row.obs(), r, done, False, info


class FamilyVecEnv(LockstepVecEnv):
    """``n_envs`` lockstep days, each row a member drawn at every reset (seeded), as an SB3 VecEnv.

    ``infos[i]["applied_action"]`` is the level centre applied in each slot (after any repair; 0 in
    an empty slot), ``infos[i]["episode"]`` the unscaled return of an ended day; :attr:`last_returns`
    the returns of the days that just ended."""

    def __init__(
        self,
        family: Family,
        mapping: ServiceMap,
        n_envs: int,
        *,
        repair: Repair = "floor",
        reward_scale: float = 0.01,
        order: str = "battery",
        seed: int | None = None,
        feasible_only: bool = True,
    ):
        S = family.n_max
        self.render_mode = None
        super().__init__(
            n_envs,
            spaces.Box(0.0, 1.0, shape=(obs_dim(S),), dtype=np.float32),
            spaces.Box(-1.0, 1.0, shape=(S,), dtype=np.float32),
        )
        self.family, self.repair_mode, self.order = family, repair, order
        self.reward_scale = float(reward_scale)
        self.draws = FamilyDraws(family, mapping, seed, feasible_only=feasible_only)
        self.last_returns: NDArray[np.float64] = np.zeros(0)
        self._ret = np.zeros(n_envs)
        self._actions: NDArray[np.float32] | None = None
        self._rows: list[_Row] = []
        self._t = 0
        self.reset()

    @property
    def problem(self) -> P3Problem:
        """The first row's member (the learner reads its fleet and day length)."""
        return self._rows[0].problem

    @property
    def n_hours(self) -> int:
        return self._rows[0].problem.n_hours

    def reset(self) -> NDArray[np.float32]:
        self._rows = [
            _Row(self.draws.problem(), self.family, self.repair_mode, self.order)
            for _ in range(self.num_envs)
        ]
        self._ret[:] = 0.0
        self._t = 0
        return np.stack([r.obs() for r in self._rows])

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_], list[dict]]:
        assert self._actions is not None
        S = self.family.n_max
        rewards = np.zeros(self.num_envs)
        infos: list[dict[str, Any]] = []
        for i, row in enumerate(self._rows):
            rewards[i], comps = row.step(self._actions[i], S)
            infos.append({"applied_action": comps["applied"]})
        self._ret += rewards
        self._t += 1
        obs = np.stack([r.obs() for r in self._rows])
        done = self._t >= self.n_hours
        self.last_returns = np.zeros(0)
        if done:
            self.last_returns = self._ret.copy()
            for i in range(self.num_envs):
                infos[i]["terminal_observation"] = obs[i]
                infos[i]["episode"] = {"r": float(self._ret[i]), "l": self.n_hours}
            obs = self.reset()
        return obs, (rewards * self.reward_scale).astype(np.float32), np.full(self.num_envs, done), infos
