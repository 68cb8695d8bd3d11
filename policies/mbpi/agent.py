"""Model-based policy iteration with a DDPG actor: :class:`ModelBasedPI` (docs/mbpi.md).

The paper's DDPG (:class:`~uav_twin.policies.ddpg.agent.ClippedDDPG`) with what the known,
deterministic hourly model allows, each an option of :class:`MBPIConfig`:

* the critic learns the actor's *exact advantage* r + gamma V(s') - V(s), both V run out on the
  model (:func:`actor_returns`), in evaluate-then-improve cycles (``refresh_every``,
  ``actor_share``) instead of DDPG's bootstrap;
* the actor is pulled to the repair's overrides (``repair_pull``) and, while the best day the
  training episodes flew beats its own, to that day (self-imitation, ``sil_weight``);
* exploration switches slots to other levels (``explore_eps``) and sends a share of the
  episodes back along the kept day to make one joint move from it (``explore_return``).

Everything it reads of the environment goes through :class:`P3VecEnv`'s public properties.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import torch as th
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.ddpg.agent import ClippedDDPG
from uav_twin.policies.mbpi.config import MODEL_PI, MBPIConfig
from uav_twin.policies.p3.day import actor_base, base_day, policy_returns
from uav_twin.policies.p3.env import Repair, action_to_levels, apply_repair, level_to_action, state_from_obs
from uav_twin.policies.p3.vecenv import P3VecEnv

_STATE = ("_adv", "_adv_pos", "_adv_age", "_sil_check", "_sil_on", "_ret_plan")  # rebuilt after a load


def actor_returns(
    problem: P3Problem, actor: Any, obs: NDArray[np.floating], *, gamma: float, reward_scale: float,
    repair: Repair, order: str,
) -> NDArray[np.float64]:  # fmt: skip
    """:func:`~uav_twin.policies.p3.day.policy_returns` of a torch actor (obs -> tanh actions),
    run without gradients."""

    def act(o: NDArray[np.float32]) -> NDArray[np.floating]:
        return actor(th.as_tensor(o)).cpu().numpy()

    with th.no_grad():
        return policy_returns(
            problem, obs, act, gamma=gamma, reward_scale=reward_scale, repair=repair, order=order
        )


class ModelBasedPI(ClippedDDPG):
    """The model-based learner on a :class:`P3VecEnv`, configured by an :class:`MBPIConfig`."""

    config: MBPIConfig

    def __init__(self, *args: Any, config: MBPIConfig = MODEL_PI, **kwargs: Any):
        self._explore_rng = np.random.default_rng(kwargs.get("seed"))
        self._ret_plan: NDArray[np.int64] | None = None  # [n_envs, 3]: on, hour of the move, finisher
        self._sil_check = -1  # update count of the last check of the actor's own day
        self._sil_on = False  # the kept day beats the actor's own day
        self._adv: NDArray[np.float32] | None = None  # [buffer_size, n_envs] advantage targets
        self._adv_pos = 0  # buffer position up to which targets exist
        self._adv_age = 0  # updates since the last full refresh
        super().__init__(*args, config=config, **kwargs)

    @property
    def p3env(self) -> P3VecEnv:
        """The environment, with the public API the learner reads."""
        if not isinstance(self.env, P3VecEnv):
            raise TypeError(f"{type(self).__name__} trains on a P3VecEnv, not {type(self.env).__name__}")
        return self.env

    def save(
        self, path: Any, exclude: Iterable[str] | None = None, include: Iterable[str] | None = None
    ) -> None:
        """SB3's save, less the learner's own state: the advantage targets and the exploration's
        plans are rebuilt after a load (for the buffer loaded beside it)."""
        super().save(path, exclude=[*(exclude or ()), *_STATE], include=include)

    def _act(self, obs: NDArray[np.float32]) -> NDArray[np.floating]:
        """The actor's noise-free actions (no gradients)."""
        with th.no_grad():
            return self.actor(th.as_tensor(obs, device=self.device)).cpu().numpy()

    # exploration ------------------------------------------------------------------------------
    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """SB3's noisy action; with ``explore_eps`` each slot also switches, with that
        probability, to the centre of one of its two other levels (uniformly), so the critic sees
        the far levels that a small Gaussian around a saturated tanh never reaches; then the
        return-then-explore episodes' actions (``explore_return``)."""
        action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
        c = self.config
        if c.explore_eps > 0 and self.num_timesteps >= learning_starts:
            rng = self._explore_rng
            flip = rng.random(action.shape) < c.explore_eps
            if flip.any():
                other = (action_to_levels(action) + rng.integers(1, 3, size=action.shape)) % 3
                action = np.where(flip, level_to_action(other), action).astype(np.float32)
                buffer_action = action
        if c.explore_return > 0 and self.num_timesteps >= learning_starts:
            action = self._return_explore(action)
            buffer_action = action
        return action, buffer_action

    def _return_explore(self, action: np.ndarray) -> np.ndarray:
        """Overwrite the actions of this hour's return-then-explore episodes (drawn per
        environment at hour 0) with the kept day's / the move / the noise-free actor's."""
        from uav_twin.policies.rollout import sample_move

        env = self.p3env
        t, T, n = env.hour, env.problem.n_hours, action.shape[0]
        rng = self._explore_rng
        if t == 0 or self._ret_plan is None:
            self._ret_plan = np.stack(
                [
                    rng.random(n) < self.config.explore_return,
                    rng.integers(0, T, size=n),
                    rng.integers(0, 2, size=n),
                ],
                axis=1,
            ).astype(np.int64)
        rows = np.flatnonzero(self._ret_plan[:, 0])
        if rows.size == 0:
            return action
        kept = env.kept_day.centres if env.kept_day is not None and self._kept_day_leads() else None
        own = self._act(np.asarray(self._last_obs)[rows])
        out = action.copy()
        for j, i in enumerate(rows):
            h, follow_kept = int(self._ret_plan[i, 1]), bool(self._ret_plan[i, 2])
            use_kept = kept is not None and (t <= h or follow_kept)
            out[i] = kept[t] if kept is not None and use_kept else own[j]
            if t == h:
                out[i] = level_to_action(sample_move(action_to_levels(out[i]), rng))
        return out.astype(np.float32)

    # the critic: exact advantages of the current actor ----------------------------------------
    def _policy_returns(self, obs: np.ndarray) -> np.ndarray:
        """[B]: the current actor's exact discounted, scaled return from each state (known model)."""
        env = self.p3env
        return actor_returns(
            env.problem, self.actor, obs, gamma=float(self.gamma), reward_scale=env.reward_scale,
            repair=env.repair_mode, order=env.order,
        )  # fmt: skip

    def _set_adv_targets(self, adv: NDArray[np.float32], pos: np.ndarray) -> None:
        """Advantage targets r + gamma (1 - done) V(s') - V(s) of the current actor at buffer rows ``pos``."""
        rb = self.buffer
        o = rb.observations[pos].reshape(-1, rb.obs_shape[0])
        o2 = rb.next_observations[pos].reshape(-1, rb.obs_shape[0])
        r = rb.rewards[pos].reshape(-1)
        d = (rb.dones[pos] * (1 - rb.timeouts[pos])).reshape(-1)
        g = self._policy_returns(np.concatenate([o2, o]))
        n = len(r)
        adv[pos] = (r + self.gamma * (1.0 - d) * g[:n] - g[n:]).reshape(len(pos), -1)

    def _adv_batch(self, batch_size: int) -> tuple[Any, th.Tensor]:
        """A replay batch and its advantage targets; new rows get targets, all rows are re-run
        under the current actor every ``refresh_every`` updates (policy evaluation on the model)."""
        rb = self.buffer
        if self._adv is None:
            self._adv = np.zeros((rb.buffer_size, rb.n_envs), dtype=np.float32)
        adv = self._adv
        upper = rb.buffer_size if rb.full else rb.pos
        if self._adv_age >= self.config.refresh_every:
            self._set_adv_targets(adv, np.arange(upper))
            self._adv_age, self._adv_pos = 0, rb.pos
        elif self._adv_pos != rb.pos:
            new = (rb.pos - self._adv_pos) % rb.buffer_size
            self._set_adv_targets(adv, (self._adv_pos + np.arange(new)) % rb.buffer_size)
            self._adv_pos = rb.pos
        self._adv_age += 1
        pos = np.random.randint(0, upper, size=batch_size)
        env = np.random.randint(0, rb.n_envs, size=batch_size)
        obs = th.as_tensor(rb.observations[pos, env], device=self.device)
        data = _Batch(obs, th.as_tensor(rb.actions[pos, env], device=self.device))
        return data, th.as_tensor(adv[pos, env][:, None], device=self.device)

    def _critic_batch(self, batch_size: int) -> tuple[Any, th.Tensor]:
        if self.config.critic_target == "rollout-adv":
            return self._adv_batch(batch_size)
        return super()._critic_batch(batch_size)

    def _critic_phase(self) -> bool:
        """rollout-adv: True in the first (1 - actor_share) of each refresh cycle, where only the
        critic fits the fresh targets (policy evaluation) before the actor moves (improvement)."""
        c = self.config
        if c.critic_target != "rollout-adv" or c.actor_share >= 1.0:
            return False
        return self._adv_age <= (1.0 - c.actor_share) * c.refresh_every

    # the actor: policy gradient, repair pull, self-imitation ----------------------------------
    def _repaired_centres(self, obs: th.Tensor, x: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """For actions ``x`` [B, N] at states ``obs``: the centre of the level the env's repair
        applies, and a 0/1 mask of the slots where that differs from the actor's own level."""
        env = self.p3env
        p = env.problem
        e, lv, t = state_from_obs(p, obs.cpu().numpy())
        asked = action_to_levels(x.cpu().numpy())
        rep = asked.copy()
        for h in np.unique(t[t < p.n_hours]):
            rows = np.flatnonzero(t == h)
            rep[rows] = apply_repair(p, env.repair_mode, int(h), lv[rows], e[rows], asked[rows])
        tgt = th.as_tensor(level_to_action(rep), device=x.device)
        return tgt, th.as_tensor(rep != asked, dtype=x.dtype, device=x.device)

    def _kept_day_leads(self, every: int = 100) -> bool:
        """Whether the env's kept best day beats the actor's own noise-free day (re-checked every
        ``every`` updates)."""
        env = self.p3env
        kept = env.kept_day
        if kept is None:
            return False
        if self._sil_check < 0 or self.gradient_updates - self._sil_check >= every:
            p = env.problem
            ev = p.evaluate(base_day(p, actor_base(self._act), env.repair_mode, env.order))
            own = ev.objective if ev.feasible else -np.inf
            self._sil_on = kept.objective > own + 1e-6
            self._sil_check = self.gradient_updates
        return self._sil_on

    def _sil_loss(self) -> th.Tensor | None:
        """``sil_weight`` x the mean square distance of the actor's actions to the kept day's level
        centres on its states, while that day beats the actor's own (else None)."""
        kept = self.p3env.kept_day if self.config.sil_weight > 0 else None
        if kept is None or not self._kept_day_leads():
            return None
        so = th.as_tensor(kept.obs, device=self.device)
        sa = th.as_tensor(kept.centres, device=self.device)
        return self.config.sil_weight * ((self.actor(so) - sa) ** 2).sum(dim=1).mean()

    def _update_actor(self, obs: th.Tensor) -> float | None:
        if self._critic_phase():  # the critic's phase: the actor only imitates (when on)
            sil_loss = self._sil_loss()
            if sil_loss is not None:
                self._step(self.actor, sil_loss)
            return None
        loss, pre = self._actor_loss(obs)
        if self.config.repair_pull > 0:
            x = th.tanh(pre)
            tgt, mask = self._repaired_centres(obs, x.detach())
            loss = loss + self.config.repair_pull * (mask * (x - tgt) ** 2).sum(dim=1).mean()
        sil_loss = self._sil_loss()
        if sil_loss is not None:
            loss = loss + sil_loss
        return self._apply_actor(loss)


class _Batch:
    """The two fields of a replay batch the advantage critic uses."""

    def __init__(self, observations: th.Tensor, actions: th.Tensor):
        self.observations, self.actions = observations, actions
