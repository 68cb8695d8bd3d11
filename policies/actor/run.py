"""How long and how a training runs (:class:`TrainRun`); the learner's options are its config."""

from __future__ import annotations

from dataclasses import dataclass

from uav_twin.policies.common.config import Config, above, at_least, option


@dataclass(frozen=True)
class TrainRun(Config):
    """How long and how a training runs (the learner's options are its config)."""

    NAME = "train"

    episodes: int = option(3000, "episodes to train in total", at_least(1, "an integer"))
    seed: int = option(0, "random seed of the networks, the buffer's sampling and the exploration")
    eval_every: int = option(
        200, "episodes between evaluations of the true objective", at_least(1, "an integer")
    )
    checkpoint_every: int = option(1000, "episodes between checkpoints", at_least(1, "an integer"))
    time_limit_s: float | None = option(
        None, "stop after this many wall seconds, writing the model (default: no limit)", above(0)
    )
    threads: int = option(1, "torch threads (at most 2 are used)", at_least(1, "an integer"))
    progress: bool = option(True, "show a progress bar")
