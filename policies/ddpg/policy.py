"""A trained P3 actor on disk, and the schedule it plans.

Model folder (``uav-twin.ddpg/1``): ``actor.pt`` (the actor's torch state dict, 2 x 400 ReLU,
tanh output) and ``meta.json`` (fleet size, horizon, training scenario and figures).
``train`` also leaves ``model.zip`` (the whole SB3 agent) there; planning needs only the actor.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.p3.env import P3Batch, action_to_levels, repair_mode
from uav_twin.twin.errors import UavTwinError

MODEL_FORMAT = "uav-twin.ddpg/1"


def build_actor(obs_dim: int, n_actions: int, net_arch: list[int]) -> Any:
    """The actor network exactly as SB3's ``actor.mu`` (Linear/ReLU stack, tanh output)."""
    import torch as th

    layers: list[Any] = []
    last = obs_dim
    for width in net_arch:
        layers += [th.nn.Linear(last, width), th.nn.ReLU()]
        last = width
    layers += [th.nn.Linear(last, n_actions), th.nn.Tanh()]
    return th.nn.Sequential(*layers)


def save_actor(model_dir: str | Path, mu: Any, meta: dict[str, Any]) -> None:
    """Write ``actor.pt`` and ``meta.json`` atomically."""
    import io

    import torch as th

    from uav_twin.twin.io import atomic_write_bytes, atomic_write_text

    d = Path(model_dir)
    buf = io.BytesIO()
    th.save({k: v.detach().cpu().clone() for k, v in mu.state_dict().items()}, buf)
    atomic_write_bytes(d / "actor.pt", buf.getvalue())
    atomic_write_text(d / "meta.json", json.dumps({"format": MODEL_FORMAT, **meta}, indent=1) + "\n")


def load_actor(model_dir: str | Path) -> tuple[Any, dict[str, Any]]:
    """(actor module in eval mode, meta); one-line errors for a missing or foreign folder."""
    import torch as th

    d = Path(model_dir)
    meta_p, actor_p = d / "meta.json", d / "actor.pt"
    if not meta_p.is_file() or not actor_p.is_file():
        raise UavTwinError(
            f"{d}: not a trained DDPG model (needs meta.json and actor.pt; make one with 'uav-twin train')"
        )
    try:
        meta = json.loads(meta_p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise UavTwinError(f"{meta_p}: not valid JSON: {err}") from None
    if meta.get("format") != MODEL_FORMAT:
        raise UavTwinError(f"{meta_p}: format must be '{MODEL_FORMAT}', got {meta.get('format')!r}")
    mu = build_actor(int(meta["obs_dim"]), int(meta["n_uavs"]), list(meta["net_arch"]))
    try:
        mu.load_state_dict(th.load(actor_p, map_location="cpu", weights_only=True))
    except Exception as err:
        raise UavTwinError(
            f"{actor_p}: cannot load the actor ({type(err).__name__}: {err})".splitlines()[0]
        ) from None
    mu.eval()
    return mu, meta


def rollout(
    problem: P3Problem, act_fn: Any, *, repair: bool | str, order: str = "index"
) -> NDArray[np.int64]:
    """The applied levels [T, N] of one deterministic episode; ``act_fn(obs[1, 2N+1]) -> [1, N]``."""
    from uav_twin.policies.rollout import actor_base, base_day

    return base_day(problem, actor_base(act_fn), repair, order)


def sample_rollouts(
    problem: P3Problem,
    act_fn: Any,
    *,
    samples: int,
    std: float = 0.3,
    seed: int = 0,
    repair: bool | str = True,
    order: str = "index",
) -> tuple[NDArray[np.int64] | None, float, int]:
    """Best feasible of ``samples`` noisy rollouts of the actor (Gaussian ``std`` on [-1, 1]).

    Returns (schedule or None, its objective, number of feasible samples); every candidate is
    scored by the one evaluator.
    """
    rng = np.random.default_rng(seed)
    env = P3Batch(problem, samples, repair=repair, order=order)
    obs = env.reset()
    levels = np.zeros((problem.n_hours, samples, problem.n_uavs), dtype=np.int64)
    for t in range(problem.n_hours):
        x = act_fn(obs) + std * rng.standard_normal((samples, problem.n_uavs))
        _, comps = env.step_agent_levels(action_to_levels(x))
        levels[t] = comps["levels"]
        obs = env.obs()
    best, best_obj, n_ok = None, -np.inf, 0
    for k in range(samples):
        ev = problem.evaluate(levels[:, k, :])
        if ev.feasible:
            n_ok += 1
            if ev.objective > best_obj:
                best, best_obj = levels[:, k, :].copy(), ev.objective
    return best, float(best_obj), n_ok


def torch_act_fn(mu: Any) -> Any:
    import torch as th

    def act(obs: NDArray[np.float32]) -> NDArray[np.float64]:
        with th.no_grad():
            return mu(th.as_tensor(obs, dtype=th.float32)).numpy().astype(np.float64)

    return act


def ddpg_schedule(
    problem: P3Problem,
    model_dir: str | Path,
    *,
    repair: bool | str | None = None,
    samples: int = 0,
    seed: int = 0,
    refine: bool = False,
) -> tuple[NDArray[np.int64], dict[str, Any]]:
    """Plan with a trained actor; ``repair`` applies the env's repair layer.

    ``repair=None`` (default): the mode the model was trained with (``meta["repair"]``; the
    'floor' repair for models without one), so a model trained with ``repair="promote"``
    plans with it; False: the raw actor; True / 'floor' / 'promote': that mode.

    ``samples = 0``: the deterministic actor (no noise).  ``samples = K > 0`` (a stated search
    trick, not the paper): also K noisy rollouts of the actor, keeping the best feasible plan
    by the evaluator (the deterministic one included).

    ``refine=True`` (decision-time planning, not the paper): the day is then improved by
    fortified rollout with the actor as its base policy (:mod:`policies.rollout`); the actor's
    own day is kept in ``info["actor_objective"]``.
    """
    mu, meta = load_actor(model_dir)
    if int(meta["n_uavs"]) != problem.n_uavs or int(meta["n_hours"]) != problem.n_hours:
        raise UavTwinError(
            f"{model_dir}: model was trained for N = {meta['n_uavs']}, {meta['n_hours']} h; the fleet has "
            f"N = {problem.n_uavs}, {problem.n_hours} h "
            f"(train one with 'uav-twin train --uavs {problem.n_uavs}')"
        )
    if repair is None:
        trained = meta.get("repair", True)
        repair = True if trained is False else trained  # a raw-trained model still plans repaired
    repair = repair_mode(repair)
    act = torch_act_fn(mu)
    order = str(meta.get("order", "index"))
    sched = rollout(problem, act, repair=repair, order=order)
    info: dict[str, Any] = {
        "model": str(model_dir),
        "repair": repair,
        "order": order,
        "trained_episodes": meta.get("episodes"),
    }
    if samples > 0:
        ev = problem.evaluate(sched)
        det = ev.objective if ev.feasible else -np.inf
        cand, obj, n_ok = sample_rollouts(
            problem, act, samples=samples, seed=seed, repair=repair, order=order
        )
        info.update(samples=samples, feasible_samples=n_ok, deterministic_objective=float(ev.objective))
        if cand is not None and obj > det:
            sched = cand
    if refine:
        import torch as th

        from uav_twin.policies.rollout import actor_base, rollout_schedule

        ev = problem.evaluate(sched)
        threads = th.get_num_threads()
        th.set_num_threads(1)  # small batched forwards: extra threads only spin against each other
        try:
            res = rollout_schedule(
                problem, base=actor_base(act), repair=repair if repair != "none" else "floor", order=order
            )
        finally:
            th.set_num_threads(threads)
        info.update(actor_objective=float(ev.objective) if ev.feasible else None, **res.info())
        if res.objective > (ev.objective if ev.feasible else -np.inf):
            sched = res.schedule
    return sched, info
