"""The stable-baselines3 the learners are built on: the public API they override, the one private
hook the model-based learner needs (``_sample_action`` reading ``_last_obs``), and the version range
pyproject.toml pins because of that hook."""

from __future__ import annotations

import inspect
import tomllib
from pathlib import Path

import numpy as np
import stable_baselines3
from packaging.requirements import Requirement
from stable_baselines3 import DDPG
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from uav_twin.policies.common import make_problem, synthetic_mapping
from uav_twin.policies.ddpg import TABLE_II
from uav_twin.policies.ddpg.agent import ClippedDDPG, LevelReplayBuffer
from uav_twin.policies.mbpi.agent import ModelBasedPI
from uav_twin.policies.p3.vecenv import P3VecEnv
from uav_twin.twin.model.scenario import Scenario

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def _params(f: object) -> list[str]:
    return list(inspect.signature(f).parameters)  # type: ignore[arg-type]


def test_the_installed_sb3_is_inside_the_pinned_range():
    deps = tomllib.loads(PYPROJECT.read_text())["project"]["dependencies"]
    (req,) = [Requirement(d) for d in deps if Requirement(d).name == "stable-baselines3"]
    assert req.specifier.contains(stable_baselines3.__version__), (req, stable_baselines3.__version__)
    assert not req.specifier.contains("2.10.0") and not req.specifier.contains("3.0.0")


def test_the_public_api_the_learners_override_has_the_signatures_they_use():
    assert _params(ReplayBuffer.add) == ["self", "obs", "next_obs", "action", "reward", "done", "infos"]
    assert _params(BaseAlgorithm.save) == ["self", "path", "exclude", "include"]
    assert _params(OffPolicyAlgorithm.train) == ["self", "gradient_steps", "batch_size"]
    assert _params(OffPolicyAlgorithm._sample_action) == ["self", "learning_starts", "action_noise", "n_envs"]


def test_the_learners_own_helpers_shadow_nothing_of_sb3():
    overrides = {"_sample_action", "_abc_impl"}  # the one SB3 hook overridden on purpose; abc's
    for cls, sb3 in ((ClippedDDPG, DDPG), (ModelBasedPI, DDPG), (LevelReplayBuffer, ReplayBuffer)):
        own = {n for n in vars(cls) if n.startswith("_") and not n.startswith("__")} - overrides
        assert not own & set(dir(sb3)), (cls.__name__, sorted(own & set(dir(sb3))))


class _Recording(ClippedDDPG):
    """Records what SB3's rollout loop hands the exploration hook."""

    def __init__(self, *args, **kwargs):
        self.seen: list[tuple[np.ndarray, int]] = []
        super().__init__(*args, **kwargs)

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        self.seen.append((np.array(self._last_obs, copy=True), n_envs))
        return super()._sample_action(learning_starts, action_noise, n_envs)


def test_sb3_asks_the_exploration_hook_for_every_step_with_the_last_observation():
    problem = make_problem(Scenario().override(**{"fleet.n_uavs": 3}), synthetic_mapping(3))
    env = P3VecEnv(problem, 2, repair="floor")
    cfg = TABLE_II.replace(buffer_size=200, batch_size=8, learning_starts=1)
    model = _Recording.from_config(env, cfg, seed=0)
    model.learn(60, progress_bar=False)  # 30 lockstep hours of 2 days: one day and a quarter
    assert len(model.seen) == 30 and all(n == 2 for _, n in model.seen)
    # each hour's observation is the state the buffer stores for that hour's transitions
    for k, (obs, _) in enumerate(model.seen):
        np.testing.assert_array_equal(model.buffer.observations[k], obs)
    # learning starts after a day (24 hours x 2 days): each later hour makes gradient_steps updates
    assert model.gradient_updates == (30 - 12) * cfg.gradient_steps
