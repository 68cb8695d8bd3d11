"""``train --family F --workers K``: K generalist trainings (seeds s .. s + K - 1) as Ray tasks,
embedded on this machine (one CPU and one torch thread each), the best kept.

Each seed trains into ``OUT/seed-S/`` (:func:`~uav_twin.policies.family.train.train_family`); the
planning model of ``OUT`` is a copy of the seed whose kept actor scores best on its validation
members (most feasible repaired days, then raw, then the mean objective).  ``OUT/seeds.json`` lists
every seed's figures.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import shutil
from pathlib import Path
from typing import Any

from uav_twin.policies.actor.run import TrainRun
from uav_twin.policies.ddpg.config import DDPGConfig
from uav_twin.policies.family.spec import Family
from uav_twin.twin.model.io import atomic_write_text
from uav_twin.twin.model.mapping import ServiceMap

KEPT = ("actor.pt", "meta.json", "eval.csv", "episodes.csv", "validation.json")


def _one_seed(family: dict, mapping: dict, out: str, config: dict, run: dict, learner: str) -> dict:
    """A Ray task: one seed's training (everything passed as JSON-ready dicts)."""
    from uav_twin.policies.actor.learners import config_from_dict
    from uav_twin.policies.family.train import train_family

    res = train_family(
        Family.from_dict(family),
        ServiceMap.from_dict(mapping),
        out,
        config_from_dict(learner, config),
        TrainRun(**run),
    )
    return {"seed": run["seed"], "out": out, **{k: res[k] for k in ("episodes", "wall_s", "best")}}


def train_family_seeds(
    family: Family, mapping: ServiceMap, out_dir: str | Path, config: DDPGConfig, run: TrainRun, workers: int
) -> dict[str, Any]:
    """Train ``workers`` seeds at once as embedded Ray tasks; the best seed's model goes to ``out_dir``."""
    import ray

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    env = {"env_vars": {"OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}}
    ray.init(
        address="local", num_cpus=workers, include_dashboard=False, runtime_env=env,
        logging_level=logging.ERROR, log_to_driver=False,
    )  # fmt: skip
    try:
        task = ray.remote(_one_seed).options(num_cpus=1, max_retries=0)
        one = dataclasses.replace(run, threads=1, progress=False)
        refs = [
            task.remote(
                family.to_dict(),
                mapping.to_dict(),
                str(out / f"seed-{run.seed + k}"),
                config.to_dict(),
                {**dataclasses.asdict(one), "seed": run.seed + k},
                config.NAME,
            )
            for k in range(workers)
        ]
        results = ray.get(refs)
    finally:
        ray.shutdown()
    best = max(results, key=lambda r: tuple(r["best"]["score"]))
    for name in KEPT:
        src = Path(best["out"]) / name
        if src.is_file():
            shutil.copyfile(src, out / name)
    atomic_write_text(out / "seeds.json", json.dumps(results, indent=1) + "\n")
    return {
        "episodes": best["episodes"],
        "wall_s": max(r["wall_s"] for r in results),
        "best": best["best"],
        "seed": best["seed"],
        "seeds": results,
    }
