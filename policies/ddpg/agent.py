"""The paper's DDPG (Sec. IV-B, Table II) on stable-baselines3.

Table II -> SB3 (every value from :class:`~uav_twin.policies.ddpg.config.DDPGConfig`):
  actor / critic 2 x 400 ReLU, tanh actor output    net_arch, ReLU (SB3 squashes with tanh)
  learning rate 1e-4 (both)                         learning_rate
  L2 regularisation 1e-4                            Adam weight_decay
  gradient threshold 1                              clip_grad_norm_ in ClippedDDPG's step (SB3 has none)
  target smoothing 0.001, update every step         tau, one soft update per gradient step
  mini-batch 512, buffer 1e6, gamma 0.99            batch_size, buffer_size, gamma
  noise variance 1.5, decay 1e-4, min 0.2           :class:`DecayingGaussianNoise` (MATLAB semantics:
                                                    var <- max(0.2, var (1 - 1e-4)) per environment step,
                                                    in the relaxed action's units (-0.5, 2.5))

As the paper says, the buffer stores the discretised action actually applied (after any repair)
as its level's centre (``store_action="applied"``, :class:`LevelReplayBuffer`).
:meth:`ClippedDDPG.train` is DDPG's update (one critic, no target noise, soft updates every step)
with the clip, split into :meth:`~ClippedDDPG._critic_batch` and :meth:`~ClippedDDPG._update_actor`
so that a learner built on this one (``policies.mbpi``) replaces only what it changes.  It is built
on SB3's public API: the algorithm's ``train`` and the replay buffer's ``add``.
"""

from __future__ import annotations

from typing import Any, Self

import numpy as np
import torch as th
from stable_baselines3 import DDPG
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import VectorizedActionNoise
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as nnf

from uav_twin.policies.ddpg.config import TABLE_II, DDPGConfig
from uav_twin.policies.p3.env import RELAXED_HALF_RANGE, action_to_levels, level_to_action
from uav_twin.policies.p3.vecenv import P3VecEnv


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


class LevelReplayBuffer(ReplayBuffer):
    """SB3's replay buffer storing the action of ``store_action``: "applied" the discretised action
    the env applied (its ``applied_action`` info, after any repair), "chosen" the chosen action's
    level centre, "raw" the action as chosen (in the agent's [-1, 1])."""

    def __init__(self, *args: Any, store_action: str = "applied", **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.store_action = store_action

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        if self.store_action == "applied" and infos and all("applied_action" in i for i in infos):
            action = np.stack([i["applied_action"] for i in infos]).astype(np.float32)
        elif self.store_action == "chosen":
            action = level_to_action(action_to_levels(action))
        super().add(obs, next_obs, action, reward, done, infos)


class ClippedDDPG(DDPG):
    """SB3 DDPG with Table II's gradient-norm clipping on actor and critic, configured by a
    :class:`DDPGConfig` (``config``); build one with :meth:`from_config`.  ``gradient_updates``
    counts its updates (critic steps)."""

    def __init__(self, *args: Any, config: DDPGConfig = TABLE_II, **kwargs: Any):
        self.config = config
        self.gradient_updates = 0
        super().__init__(*args, **kwargs)
        self.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default makes a temp folder

    @classmethod
    def from_config(cls, env: P3VecEnv, config: DDPGConfig, *, seed: int = 0, device: str = "cpu") -> Self:
        """A fresh agent on ``env``; exploration lasts ``config.learning_starts`` episodes (none
        with a warm start)."""
        c = config
        noise = DecayingGaussianNoise(
            env.num_envs, env.problem.n_uavs, c.noise_var, c.noise_decay, c.noise_var_min, seed=seed
        )
        starts = 0 if c.warm_start != "none" else c.learning_starts * env.problem.n_hours
        return cls(
            "MlpPolicy",
            env,
            config=c,
            learning_rate=c.learning_rate,
            buffer_size=c.buffer_size,
            learning_starts=starts,
            batch_size=c.batch_size,
            tau=c.tau,
            gamma=c.gamma,
            train_freq=(1, "step"),
            gradient_steps=c.gradient_steps,
            action_noise=noise,
            replay_buffer_class=LevelReplayBuffer,
            replay_buffer_kwargs={"store_action": c.store_action},
            policy_kwargs={
                "net_arch": list(c.net_arch),
                "activation_fn": th.nn.ReLU,
                "optimizer_kwargs": {"weight_decay": c.weight_decay},
            },
            seed=seed,
            device=device,
            verbose=0,
        )

    @property
    def buffer(self) -> ReplayBuffer:
        """The replay buffer (set up with the model)."""
        if self.replay_buffer is None:
            raise RuntimeError("the agent has no replay buffer yet")
        return self.replay_buffer

    def _step(self, net: Any, loss: th.Tensor) -> None:
        """One optimiser step of ``net`` (actor or critic) on ``loss``, gradient norm clipped."""
        net.optimizer.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(net.parameters(), self.config.max_grad_norm)
        net.optimizer.step()

    def _critic_batch(self, batch_size: int) -> tuple[Any, th.Tensor]:
        """A replay batch and the critic's targets for it: DDPG's one-step bootstrap from the
        target networks (run without gradients)."""
        data = self.buffer.sample(batch_size, env=self.get_vec_normalize_env())
        next_actions = self.actor_target(data.next_observations)
        if self.config.target_discrete:  # the level centre the env applies
            next_actions = snap_to_level_centres(next_actions)
        next_q = self.critic_target(data.next_observations, next_actions)[0]
        return data, data.rewards + (1 - data.dones) * self.gamma * next_q

    def _actor_loss(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """(-Q(s, actor(s)) plus the pre-tanh penalty, the actor's pre-tanh outputs)."""
        feats = self.actor.extract_features(obs, self.actor.features_extractor)
        pre = self.actor.mu[:-1](feats)  # before the tanh output layer
        loss = -self.critic.q1_forward(obs, th.tanh(pre)).mean()
        if self.config.preact_l2 > 0:
            loss = loss + self.config.preact_l2 * preact_penalty(pre, self.config.preact_margin)
        return loss, pre

    def _apply_actor(self, loss: th.Tensor) -> float:
        """Step the actor on ``loss`` and soft-update its target; the loss's value."""
        value = loss.item()
        self._step(self.actor, loss)
        polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
        return value

    def _update_actor(self, obs: th.Tensor) -> float | None:
        """The actor's update on the batch's states; its loss (None: the actor did not move)."""
        return self._apply_actor(self._actor_loss(obs)[0])

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """``gradient_steps`` updates of the critic, each followed by one of the actor, on replay
        batches of ``batch_size`` (the learning rate is constant: Table II's)."""
        self._train(gradient_steps, batch_size, actor=True)

    def train_critic(self, gradient_steps: int, batch_size: int) -> None:
        """:meth:`train` with the actor held still: the critic's policy evaluation of it."""
        self._train(gradient_steps, batch_size, actor=False)

    def _train(self, gradient_steps: int, batch_size: int, *, actor: bool) -> None:
        self.policy.set_training_mode(True)
        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            self.gradient_updates += 1
            with th.no_grad():
                data, target_q = self._critic_batch(batch_size)
            current_q = self.critic(data.observations, data.actions)[0]
            critic_loss = nnf.mse_loss(current_q, target_q)
            critic_losses.append(critic_loss.item())
            self._step(self.critic, critic_loss)
            polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
            if not actor:
                continue
            actor_loss = self._update_actor(data.observations)
            if actor_loss is not None:
                actor_losses.append(actor_loss)
        self.logger.record("train/learning_rate", self.learning_rate)
        self.logger.record("train/n_updates", self.gradient_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", float(np.mean(actor_losses)))
        self.logger.record("train/critic_loss", float(np.mean(critic_losses)))
