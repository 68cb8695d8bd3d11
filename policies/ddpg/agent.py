"""The DDPG agent of Table II on stable-baselines3.

Table II -> SB3:
  actor / critic 2 x 400 ReLU, tanh actor output    net_arch=[400, 400], ReLU (SB3 squashes with tanh)
  learning rate 1e-4 (both)                         learning_rate=1e-4
  L2 regularisation 1e-4                            optimizer_kwargs={"weight_decay": 1e-4}
  gradient threshold 1                              :class:`ClippedDDPG` (SB3 has none): clip_grad_norm_(1)
  target smoothing 0.001, update every step         tau=0.001, one soft update per gradient step
  mini-batch 512, buffer 1e6, gamma 0.99            batch_size, buffer_size, gamma
  noise variance 1.5, decay 1e-4, min 0.2           :class:`DecayingGaussianNoise` (MATLAB semantics:
                                                    var <- max(0.2, var (1 - 1e-4)) per environment step,
                                                    in the relaxed action's units (-0.5, 2.5))

Stated options beyond Table II (``hp`` keys, all off by default): ``preact_l2``, ``store_action``
("applied" / "chosen" / "raw"), ``target_discrete``, ``critic_target`` ("td" / "rollout-adv"),
``refresh_every``, ``actor_share``, ``repair_pull``, ``explore_eps``, ``preact_margin``,
``sil_weight``, ``explore_return``; see
TABLE_II's comments and docs/p3.md.  ``PRESET_MODEL_PI`` bundles the ones of the learner that
reaches 97 % of the optimum in the nine bench cases (docs/p3.md, session 5).
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DDPG
from stable_baselines3.common.noise import VectorizedActionNoise
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.common.vec_env import VecEnv
from torch.nn import functional as nnf

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.p3.env import P3Batch, action_to_levels

TABLE_II: dict[str, Any] = {
    "net_arch": [400, 400],
    "learning_rate": 1e-4,
    "weight_decay": 1e-4,
    "max_grad_norm": 1.0,
    "tau": 0.001,
    "batch_size": 512,
    "buffer_size": 1_000_000,
    "gamma": 0.99,
    "noise_var": 1.5,
    "noise_decay": 1e-4,
    "noise_var_min": 0.2,
    # not in Table II: an L2 penalty on the actor's pre-tanh activations (0 = off).  Without it
    # the actor saturates at +-1 within a few hundred episodes and its gradient vanishes.
    "preact_l2": 0.0,
    # the paper stores the discretised action actually applied; False stores SB3's raw action
    "store_applied": True,
    # which action the replay buffer stores (overrides store_applied when set):
    #   "applied": the discretised action after any repair (the paper's wording; = "chosen"
    #              without repair), "chosen": the discretised action the actor + noise chose,
    #              before the repair (the repair is then part of the environment, so the critic
    #              judges the actor's own outputs), "raw": SB3's continuous action
    "store_action": None,
    # not in Table II: bootstrap from the *discretised* target action (the level centre the env
    # would apply), as the buffer holds only level centres; the raw tanh output (often +-1,
    # beyond the centres +-2/3) is an action the critic never saw, and its extrapolated value
    # inflates every target (measured: Q about 1.5-10 x the true value)
    "target_discrete": False,
    # not in Table II: the critic's target.  "td" is DDPG's one-step bootstrap from the target
    # critic; "rollout-adv": the critic learns the advantage A(s, a) = r + gamma V(s') - V(s) of
    # the current actor, both V exact returns run out on the known hourly model
    # (policies/ddpg/rollout.py): no bootstrap chain and no value offset to resolve
    "critic_target": "td",
    # not in Table II: where the env's repair overrode the actor's own (noise-free) level, pull
    # the actor's output towards the repaired level's centre with this L2 weight (0 = off).
    # Without it the actor learns "all charge" and lets the floor repair pick the servers; its
    # outputs then sit where one slot's change does nothing (the repair restores the count)
    "repair_pull": 0.0,
    # rollout-adv only: re-run every stored transition's target under the current actor every
    # this many updates (new transitions get theirs when they arrive)
    "refresh_every": 2000,
    # rollout-adv only: the actor updates in the last actor_share of each refresh cycle (1 = always)
    "actor_share": 1.0,
    # not in Table II: self-imitation (Oh et al., ICML 2018).  The best feasible day any training
    # episode has flown (by the objective) is kept; while it beats the actor's own noise-free day,
    # the actor update adds this weight x the square distance of its actions to that day's
    # applied level centres on that day's 24 states (0 = off)
    "sil_weight": 0.0,
    # not in Table II: return-then-explore episodes (Go-Explore, Ecoffet et al., Nature 2021, on
    # the known deterministic model).  Each training episode is, with this probability, one in
    # which the agent flies the kept best day (self-imitation's) up to a random hour, makes one
    # joint move there (one or two UAVs, or a block of the k >= 3 fullest / emptiest at one
    # level, to another level), and finishes the day noise-free with its own actor or the kept
    # day's slot actions (even odds).  Without a kept day that beats the actor's own, it starts
    # from the actor's noise-free day instead (0 = off)
    "explore_return": 0.0,
}
# The learner that reaches 97 % of the exact optimum on this CPU (docs/p3.md, session 3): Table II
# networks, rates, batch, buffer, gamma, tau and clipping, with the critic fitted to the actor's
# exact advantages on the known model in short evaluate-then-improve cycles, the actor pulled to
# the repair's overrides, a constant exploration variance of 0.05 with level switches, and a
# pre-tanh penalty beyond +-2 that keeps slots from saturating, (session 5) self-imitation
# of the best day its own episodes flew, and (session 6) half the episodes returning to that day
# and exploring one joint move from it.  Train with order="battery" and repair="floor"
# (PRESET_TRAIN).
PRESET_MODEL_PI: dict[str, Any] = {
    "store_action": "applied",
    "critic_target": "rollout-adv",
    "repair_pull": 3.0,
    "noise_var": 0.05,
    "noise_var_min": 0.05,
    "refresh_every": 500,
    "actor_share": 0.1,
    "explore_eps": 0.03,
    "preact_l2": 0.1,
    "preact_margin": 2.0,
    "sil_weight": 1.0,
    "explore_return": 0.5,
}
# (Session 3's preset, which trained the model shipped before session 5: refresh 1000, share 0.2,
# no level switches, no pre-activation penalty, no self-imitation.)
PRESETS: dict[str, dict[str, Any]] = {"table-ii": {}, "model-pi": PRESET_MODEL_PI}
PRESET_TRAIN: dict[str, dict[str, Any]] = {
    "table-ii": {},
    "model-pi": {"order": "battery", "repair": "floor"},
}
RELAXED_HALF_RANGE = 1.5  # [-1, 1] -> (-0.5, 2.5): relaxed = 1 + 1.5 x


def resolve_preset(preset: str | None, given: dict[str, Any], defaults: dict[str, Any]) -> dict[str, Any]:
    """For each key of ``defaults``: the value in ``given`` (None = unset), else the preset's
    (its training keys, then its hp), else the default.  Shared by ``uav-twin train`` and the bench."""
    chosen = {**PRESETS[preset], **PRESET_TRAIN[preset]} if preset else {}
    return {k: given[k] if given.get(k) is not None else chosen.get(k, d) for k, d in defaults.items()}


class DecayingGaussianNoise(VectorizedActionNoise):
    """Gaussian exploration noise whose variance decays per environment step (Table II)."""

    def __init__(
        self,
        n_envs: int,
        n_actions: int,
        var: float = 1.5,
        decay: float = 1e-4,
        var_min: float = 0.2,
        seed: int | None = None,
    ):
        self.n_envs = int(n_envs)
        self.n_actions = int(n_actions)
        self.var0, self.decay, self.var_min = float(var), float(decay), float(var_min)
        self.steps = 0
        self.rng = np.random.default_rng(seed)

    @property
    def noises(self) -> list[Any]:  # SB3's per-env noise list: not used by white noise
        return []

    @noises.setter
    def noises(self, value: Any) -> None:
        return None

    @property
    def var(self) -> float:
        return max(self.var_min, self.var0 * (1.0 - self.decay) ** self.steps)

    def __call__(self) -> np.ndarray:
        std = np.sqrt(self.var) / RELAXED_HALF_RANGE  # relaxed units -> the agent's [-1, 1]
        self.steps += self.n_envs
        return (std * self.rng.standard_normal((self.n_envs, self.n_actions))).astype(np.float32)

    def reset(self, indices: Any = None) -> None:  # white noise: nothing to reset
        return None

    def __repr__(self) -> str:
        return f"DecayingGaussianNoise(var={self.var:.3f}, steps={self.steps})"


def level_to_action(levels: np.ndarray) -> np.ndarray:
    """The centre of each level's interval in the agent's [-1, 1]: 0 -> -2/3, 1 -> 0, 2 -> 2/3."""
    return ((np.asarray(levels, dtype=np.float64) - 1.0) / RELAXED_HALF_RANGE).astype(np.float32)


def preact_penalty(pre: th.Tensor, margin: float = 0.0) -> th.Tensor:
    """Mean square of the actor's pre-tanh outputs beyond ``margin`` (all of them at 0): zero
    inside, so it only keeps a slot from saturating (tanh(2) = 0.96 still rounds to its level)."""
    over = nnf.relu(pre.abs() - margin) if margin > 0 else pre
    return (over**2).mean()


def snap_to_level_centres(x: th.Tensor) -> th.Tensor:
    """Torch twin of ``level_to_action(action_to_levels(x))``: each action to its level's centre
    (rounded in float64 as the env does, so boundary values fall on the same side)."""
    lv = th.floor(1.0 + RELAXED_HALF_RANGE * x.double().clamp(-1.0, 1.0) + 0.5).clamp(0, 2)
    return ((lv - 1.0) / RELAXED_HALF_RANGE).to(x.dtype)


class ClippedDDPG(DDPG):
    """SB3 DDPG with the gradient-norm clipping of Table II on actor and critic.

    As the paper (Sec. IV-B), the replay buffer stores the *discretised action actually
    applied* (after any repair), as the centre of its level's interval, when the env reports
    it in ``infos[i]["applied_action"]``.  ``actor_frozen`` trains the critic only;
    ``preact_l2`` adds an L2 penalty on the actor's pre-tanh activations (not Table II), on
    their part beyond ``preact_margin`` when that is > 0 (a saturated tanh passes no gradient:
    a slot stuck at -1 never learns that another level pays).
    """

    def __init__(
        self,
        *args: Any,
        max_grad_norm: float = 1.0,
        preact_l2: float = 0.0,
        store_applied: bool = True,
        store_action: str | None = None,
        target_discrete: bool = False,
        critic_target: str = "td",
        repair_pull: float = 0.0,
        refresh_every: int = 2000,
        actor_share: float = 1.0,
        explore_eps: float = 0.0,
        preact_margin: float = 0.0,
        sil_weight: float = 0.0,
        explore_return: float = 0.0,
        **kwargs: Any,
    ):
        if critic_target not in ("td", "rollout-adv"):
            raise ValueError(f"critic_target must be td or rollout-adv, got {critic_target!r}")
        if not 0.0 <= explore_eps <= 1.0:
            raise ValueError(f"explore_eps must be in [0, 1], got {explore_eps!r}")
        if preact_margin < 0:
            raise ValueError(f"preact_margin must be >= 0, got {preact_margin!r}")
        if sil_weight < 0:
            raise ValueError(f"sil_weight must be >= 0, got {sil_weight!r}")
        if not 0.0 <= explore_return <= 1.0:
            raise ValueError(f"explore_return must be in [0, 1], got {explore_return!r}")
        self.explore_return = float(explore_return)
        self._ret_plan: np.ndarray | None = None  # [n_envs, 3]: on, hour of the move, finisher
        self.sil_weight = float(sil_weight)
        self._sil_check = -1  # update count of the last check of the actor's own day
        self._sil_on = False  # the kept day beats the actor's own day
        self.preact_margin = float(preact_margin)
        self.explore_eps = float(explore_eps)
        self._explore_rng = np.random.default_rng(kwargs.get("seed"))
        self.actor_share = float(actor_share)
        self.repair_pull = float(repair_pull)
        self.refresh_every = int(refresh_every)
        self._adv: np.ndarray | None = None  # [buffer_size, n_envs] advantage targets
        self._adv_pos = 0  # buffer position up to which targets exist
        self._adv_age = 0  # updates since the last full refresh
        self.critic_target_mode = critic_target
        self.target_discrete = bool(target_discrete)
        self.max_grad_norm = float(max_grad_norm)
        self.preact_l2 = float(preact_l2)
        self.store_applied = bool(store_applied)
        if store_action is None:
            store_action = "applied" if store_applied else "raw"
        if store_action not in ("applied", "chosen", "raw"):
            raise ValueError(f"store_action must be applied, chosen or raw, got {store_action!r}")
        self.store_action = store_action
        self.actor_frozen = False
        super().__init__(*args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        # the advantage targets are recomputed after a load (for the buffer loaded beside it)
        return [
            *super()._excluded_save_params(),
            *("actor_frozen", "_adv", "_adv_pos", "_adv_age", "_sil_check", "_sil_on", "_ret_plan"),
        ]

    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """SB3's noisy action; with ``explore_eps`` each slot also switches, with that
        probability, to the centre of one of its two other levels (uniformly), so the critic sees
        the far levels that a small Gaussian around a saturated tanh never reaches."""
        action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
        if self.explore_eps > 0 and self.num_timesteps >= learning_starts:
            rng = self._explore_rng
            flip = rng.random(action.shape) < self.explore_eps
            if flip.any():
                other = (action_to_levels(action) + rng.integers(1, 3, size=action.shape)) % 3
                action = np.where(flip, level_to_action(other), action).astype(np.float32)
                buffer_action = action
        if self.explore_return > 0 and self.num_timesteps >= learning_starts:
            action = self._return_explore(action)
            buffer_action = action
        return action, buffer_action

    def _return_explore(self, action: np.ndarray) -> np.ndarray:
        """``explore_return``: overwrite the actions of this hour's return-then-explore episodes
        (drawn per environment at hour 0) with the kept day's / the move / the noise-free actor's."""
        from uav_twin.policies.rollout import sample_move

        batch = self.env.batch  # type: ignore[union-attr]
        t, T, n = int(batch.t), batch.problem.n_hours, action.shape[0]
        rng = self._explore_rng
        if t == 0 or self._ret_plan is None:
            self._ret_plan = np.stack(
                [rng.random(n) < self.explore_return, rng.integers(0, T, size=n), rng.integers(0, 2, size=n)],
                axis=1,
            ).astype(np.int64)
        rows = np.flatnonzero(self._ret_plan[:, 0])
        if rows.size == 0:
            return action
        kept = self.env.best_day[2] if self._kept_day_leads() else None  # type: ignore[union-attr]
        with th.no_grad():
            own = self.actor(th.as_tensor(self._last_obs[rows], device=self.device)).cpu().numpy()
        out = action.copy()
        for j, i in enumerate(rows):
            h, follow_kept = int(self._ret_plan[i, 1]), bool(self._ret_plan[i, 2])
            use_kept = kept is not None and (t <= h or follow_kept)
            out[i] = kept[t] if use_kept else own[j]
            if t == h:
                out[i] = level_to_action(sample_move(action_to_levels(out[i]), rng))
        return out.astype(np.float32)

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:
        mode = self.store_action
        if mode == "applied" and infos and all("applied_action" in i for i in infos):
            buffer_action = np.stack([i["applied_action"] for i in infos]).astype(np.float32)
        elif mode == "chosen":
            buffer_action = level_to_action(action_to_levels(buffer_action))
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    def _policy_returns(self, obs: np.ndarray) -> np.ndarray:
        """[B]: the current actor's exact discounted, scaled return from each state (known model)."""
        from uav_twin.policies.ddpg.rollout import actor_returns

        venv = self.env
        batch = venv.batch  # type: ignore[union-attr]
        return actor_returns(
            batch.problem,
            self.actor,
            obs,
            gamma=float(self.gamma),
            reward_scale=float(venv.reward_scale),  # type: ignore[union-attr]
            repair=batch.repair_mode,
            order=batch.order,
        )

    def _set_adv_targets(self, pos: np.ndarray) -> None:
        """Advantage targets r + gamma (1 - done) V(s') - V(s) of the current actor at buffer rows ``pos``."""
        rb = self.replay_buffer
        o = rb.observations[pos].reshape(-1, rb.obs_shape[0])  # type: ignore[union-attr]
        o2 = rb.next_observations[pos].reshape(-1, rb.obs_shape[0])  # type: ignore[union-attr]
        r = rb.rewards[pos].reshape(-1)  # type: ignore[union-attr]
        d = (rb.dones[pos] * (1 - rb.timeouts[pos])).reshape(-1)  # type: ignore[union-attr]
        g = self._policy_returns(np.concatenate([o2, o]))
        n = len(r)
        adv = r + self.gamma * (1.0 - d) * g[:n] - g[n:]
        self._adv[pos] = adv.reshape(len(pos), -1)  # type: ignore[index]

    def _adv_batch(self, batch_size: int) -> tuple[Any, th.Tensor]:
        """A replay batch and its advantage targets; new rows get targets, all rows are re-run
        under the current actor every ``refresh_every`` updates (policy evaluation on the model)."""
        rb = self.replay_buffer
        if self._adv is None:
            self._adv = np.zeros((rb.buffer_size, rb.n_envs), dtype=np.float32)  # type: ignore[union-attr]
        upper = rb.buffer_size if rb.full else rb.pos  # type: ignore[union-attr]
        if self._adv_age >= self.refresh_every:
            self._set_adv_targets(np.arange(upper))
            self._adv_age, self._adv_pos = 0, rb.pos  # type: ignore[union-attr]
        elif self._adv_pos != rb.pos:  # type: ignore[union-attr]
            new = (rb.pos - self._adv_pos) % rb.buffer_size  # type: ignore[union-attr]
            self._set_adv_targets((self._adv_pos + np.arange(new)) % rb.buffer_size)  # type: ignore[union-attr]
            self._adv_pos = rb.pos  # type: ignore[union-attr]
        self._adv_age += 1
        pos = np.random.randint(0, upper, size=batch_size)
        env = np.random.randint(0, rb.n_envs, size=batch_size)  # type: ignore[union-attr]
        data = SimpleNamespace(
            observations=th.as_tensor(rb.observations[pos, env], device=self.device),  # type: ignore[union-attr]
            actions=th.as_tensor(rb.actions[pos, env], device=self.device),  # type: ignore[union-attr]
        )
        tgt = th.as_tensor(self._adv[pos, env][:, None], device=self.device)
        return data, tgt

    def _critic_phase(self) -> bool:
        """rollout-adv: True in the first (1 - actor_share) of each refresh cycle, where only the
        critic fits the fresh targets (policy evaluation) before the actor moves (improvement)."""
        if self.critic_target_mode != "rollout-adv" or self.actor_share >= 1.0:
            return False
        return self._adv_age <= (1.0 - self.actor_share) * self.refresh_every

    def _repaired_centres(self, obs: th.Tensor, x: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """For actions ``x`` [B, N] at states ``obs``: the centre of the level the env's repair
        applies, and a 0/1 mask of the slots where that differs from the actor's own level."""
        from uav_twin.policies.ddpg.rollout import state_from_obs
        from uav_twin.policies.p3.env import apply_repair

        batch = self.env.batch  # type: ignore[union-attr]
        p = batch.problem
        e, lv, t = state_from_obs(p, obs.cpu().numpy())
        asked = action_to_levels(x.cpu().numpy())
        rep = asked.copy()
        for h in np.unique(t[t < p.n_hours]):
            rows = np.flatnonzero(t == h)
            rep[rows] = apply_repair(p, batch.repair_mode, int(h), lv[rows], e[rows], asked[rows])
        tgt = th.as_tensor(level_to_action(rep), device=x.device)
        return tgt, th.as_tensor(rep != asked, dtype=x.dtype, device=x.device)

    def _sil_target(self, every: int = 100) -> tuple[th.Tensor, th.Tensor] | None:
        """Self-imitation: (states [T, 2N+1], level centres [T, N]) of the best day flown, while it
        beats the actor's own noise-free day (re-checked every ``every`` updates), else None."""
        best = getattr(self.env, "best_day", None) if self.sil_weight > 0 else None
        if best is None or not self._kept_day_leads(every):
            return None
        return th.as_tensor(best[1], device=self.device), th.as_tensor(best[2], device=self.device)

    def _kept_day_leads(self, every: int = 100) -> bool:
        """Whether the VecEnv's kept best day beats the actor's own noise-free day (re-checked
        every ``every`` updates)."""
        best = getattr(self.env, "best_day", None)
        if best is None:
            return False
        if self._sil_check < 0 or self._n_updates - self._sil_check >= every:
            from uav_twin.policies.ddpg.policy import rollout

            batch = self.env.batch  # type: ignore[union-attr]
            p = batch.problem
            with th.no_grad():
                act = lambda o: self.actor(th.as_tensor(o, device=self.device)).cpu().numpy()  # noqa: E731
                ev = p.evaluate(rollout(p, act, repair=batch.repair_mode, order=batch.order))
            own = ev.objective if ev.feasible else -np.inf
            self._sil_on = best[0] > own + 1e-6
            self._sil_check = self._n_updates
        return self._sil_on

    def _sil_loss(self) -> th.Tensor | None:
        """``sil_weight`` x the mean square distance of the actor's actions to the kept day's level
        centres on its states, while self-imitation is on (else None)."""
        sil = self._sil_target()
        if sil is None:
            return None
        so, sa = sil
        return self.sil_weight * ((self.actor(so) - sa) ** 2).sum(dim=1).mean()

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            with th.no_grad():
                if self.critic_target_mode == "rollout-adv":
                    data, target_q = self._adv_batch(batch_size)
                else:
                    data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
                    next_actions = self.actor_target(data.next_observations)
                    if self.target_discrete:  # the level centre the env applies
                        next_actions = snap_to_level_centres(next_actions)
                    next_q = self.critic_target(data.next_observations, next_actions)[0]
                    target_q = data.rewards + (1 - data.dones) * self.gamma * next_q
            current_q = self.critic(data.observations, data.actions)[0]
            critic_loss = nnf.mse_loss(current_q, target_q)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            th.nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
            self.critic.optimizer.step()

            polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
            if self.actor_frozen:
                continue
            if self._critic_phase():  # the critic's phase: the actor only imitates (when on)
                sil_loss = self._sil_loss()
                if sil_loss is not None:
                    self.actor.optimizer.zero_grad()
                    sil_loss.backward()
                    th.nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
                    self.actor.optimizer.step()
                continue
            feats = self.actor.extract_features(data.observations, self.actor.features_extractor)
            pre = self.actor.mu[:-1](feats)  # before the tanh output layer
            actor_loss = -self.critic.q1_forward(data.observations, th.tanh(pre)).mean()
            if self.preact_l2 > 0:
                actor_loss = actor_loss + self.preact_l2 * preact_penalty(pre, self.preact_margin)
            if self.repair_pull > 0:
                x = th.tanh(pre)
                tgt, mask = self._repaired_centres(data.observations, x.detach())
                actor_loss = actor_loss + self.repair_pull * (mask * (x - tgt) ** 2).sum(dim=1).mean()
            sil_loss = self._sil_loss()
            if sil_loss is not None:
                actor_loss = actor_loss + sil_loss
            actor_losses.append(actor_loss.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            th.nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
            self.actor.optimizer.step()
            polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", float(np.mean(actor_losses)))
        self.logger.record("train/critic_loss", float(np.mean(critic_losses)))


class P3VecEnv(VecEnv):
    """:class:`P3Batch` as an SB3 VecEnv (lockstep episodes, auto-reset, scaled rewards).

    ``infos[i]["episode"]`` carries the unscaled episode return; ``last_returns`` the
    returns of the episodes that just ended.
    """

    def __init__(
        self,
        problem: P3Problem,
        n_envs: int,
        *,
        repair: bool | str = False,
        reward_scale: float = 0.01,
        order: str = "index",
    ):
        N = problem.n_uavs
        obs_space = spaces.Box(0.0, 1.0, shape=(2 * N + 1,), dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, shape=(N,), dtype=np.float32)
        self.render_mode = None
        super().__init__(n_envs, obs_space, act_space)
        self.batch = P3Batch(problem, n_envs, repair=repair, order=order)
        self.reward_scale = float(reward_scale)
        self._ret = np.zeros(n_envs)
        self._actions: np.ndarray | None = None
        self.last_returns: np.ndarray = np.zeros(0)
        T = problem.n_hours
        self._day_obs = np.zeros((T, n_envs, 2 * N + 1), dtype=np.float32)
        self._day_act = np.zeros((T, n_envs, N), dtype=np.float32)
        self._day_obj = np.zeros(n_envs)
        self._day_ok = np.ones(n_envs, dtype=bool)
        # (objective, states [T, 2N+1], applied level centres [T, N]) of the best feasible day
        self.best_day: tuple[float, np.ndarray, np.ndarray] | None = None
        self._obs = self.batch.obs()  # the last observation returned

    def reset(self) -> np.ndarray:
        self._ret[:] = 0.0
        self._day_obj[:] = 0.0
        self._day_ok[:] = True
        self._obs = self.batch.reset()
        return self._obs

    def _keep_best_day(self) -> None:
        """Keep the best feasible day of the episodes that just ended (the evaluator's objective:
        served users + C x (harvest - consumption), every hour's C3.1 / C3.2 checked)."""
        v = np.where(self._day_ok, self._day_obj, -np.inf)
        i = int(np.argmax(v))
        if np.isfinite(v[i]) and (self.best_day is None or v[i] > self.best_day[0] + 1e-6):
            self.best_day = (float(v[i]), self._day_obs[:, i].copy(), self._day_act[:, i].copy())

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        t = self.batch.t
        self._day_obs[t] = self._obs  # the state these actions were chosen in
        obs, r, done, comps = self.batch.step(self._actions)
        self._ret += r
        dones = np.full(self.num_envs, bool(done))
        applied = level_to_action(comps["agent_levels"])
        self._day_act[t] = applied
        self._day_obj += comps["objective"]
        self._day_ok &= ~(comps["c31"] | comps["c32"])
        if done:
            self._keep_best_day()
        infos: list[dict[str, Any]] = [{"applied_action": applied[i]} for i in range(self.num_envs)]
        self.last_returns = np.zeros(0)
        if done:
            self.last_returns = self._ret.copy()
            for i in range(self.num_envs):
                infos[i]["terminal_observation"] = obs[i]
                infos[i]["episode"] = {"r": float(self._ret[i]), "l": self.batch.problem.n_hours}
            obs = self.reset()
        self._obs = obs
        return obs, (r * self.reward_scale).astype(np.float32), dones, infos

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


def make_agent(
    env: P3VecEnv,
    *,
    seed: int = 0,
    gradient_steps: int = -1,
    learning_starts: int = 2400,
    device: str = "cpu",
    hp: dict[str, Any] | None = None,
) -> ClippedDDPG:
    """A fresh Table II agent on ``env``; ``gradient_steps=-1``: one update per environment step."""
    h = {**TABLE_II, **(hp or {})}
    noise = DecayingGaussianNoise(
        env.num_envs,
        env.action_space.shape[0],
        h["noise_var"],
        h["noise_decay"],
        h["noise_var_min"],
        seed=seed,
    )
    return ClippedDDPG(
        "MlpPolicy",
        env,
        learning_rate=h["learning_rate"],
        buffer_size=h["buffer_size"],
        learning_starts=learning_starts,
        batch_size=h["batch_size"],
        tau=h["tau"],
        gamma=h["gamma"],
        train_freq=(1, "step"),
        gradient_steps=gradient_steps,
        action_noise=noise,
        policy_kwargs={
            "net_arch": list(h["net_arch"]),
            "activation_fn": th.nn.ReLU,
            "optimizer_kwargs": {"weight_decay": h["weight_decay"]},
        },
        max_grad_norm=h["max_grad_norm"],
        preact_l2=h["preact_l2"],
        store_applied=h["store_applied"],
        store_action=h.get("store_action"),
        target_discrete=bool(h.get("target_discrete", False)),
        critic_target=str(h.get("critic_target", "td")),
        repair_pull=float(h.get("repair_pull", 0.0)),
        refresh_every=int(h.get("refresh_every", 2000)),
        actor_share=float(h.get("actor_share", 1.0)),
        explore_eps=float(h.get("explore_eps", 0.0)),
        preact_margin=float(h.get("preact_margin", 0.0)),
        sil_weight=float(h.get("sil_weight", 0.0)),
        explore_return=float(h.get("explore_return", 0.0)),
        seed=seed,
        device=device,
        verbose=0,
    )
