"""Planning with a trained actor (either learner's): the ``ddpg`` planner of ``uav-twin plan``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.actor.learners import PRESETS
from uav_twin.policies.actor.model import ModelMeta, ScenarioMismatchError, load_actor, scenario_differences
from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.p3.day import ActFn, actor_base, base_day, base_flight, fly
from uav_twin.policies.p3.env import P3Batch, Repair, action_to_levels, repair_mode
from uav_twin.twin.model.errors import UavTwinError


def torch_act_fn(mu: Any) -> ActFn:
    """A torch actor as a numpy function, run without gradients."""
    import torch as th

    def act(obs: NDArray[np.float32]) -> NDArray[np.float64]:
        with th.no_grad():
            return mu(th.as_tensor(obs, dtype=th.float32)).numpy().astype(np.float64)

    return act


def rollout(problem: P3Problem, act_fn: ActFn, *, repair: Repair, order: str = "index") -> NDArray[np.int64]:
    """The applied levels [T, N] of the actor's deterministic day."""
    return base_day(problem, actor_base(act_fn), repair, order)


#: the noise scales of :func:`sample_rollouts` (on actions in [-1, 1]), one per sample in turn: which
#: scale finds the best day differs by scenario (0.1 on one held-out member of the shipped family,
#: 0.2 on another, 0.3 on a third; 0.4 and above mostly break the day)
NOISE_STDS = (0.05, 0.1, 0.2, 0.3)


def sample_rollouts(
    problem: P3Problem,
    act_fn: ActFn,
    *,
    samples: int,
    std: float | tuple[float, ...] = NOISE_STDS,
    seed: int = 0,
    repair: Repair = "floor",
    order: str = "index",
    shield: bool = True,
) -> tuple[NDArray[np.int64] | None, float, int]:
    """Best feasible of ``samples`` noisy days of the actor, flown side by side in one batch.

    Sample k's actions get Gaussian noise of scale ``std[k % len(std)]`` (a float: one scale for
    all); each day passes the repair and (``shield``) the planning shield, so every sample keeps
    C3.1 / C3.2 wherever a backup planner can finish the day from the start.  Returns (schedule or
    None, its objective, number of feasible samples); every candidate is scored by the one
    evaluator.
    """
    rng = np.random.default_rng(seed)
    scales = np.resize(np.atleast_1d(np.asarray(std, dtype=np.float64)), samples)[:, None]
    env = P3Batch(problem, samples, repair=repair, order=order, shield=shield)
    env.reset()

    def noisy(b: P3Batch) -> NDArray[np.int64]:
        x = act_fn(b.obs()) + scales * rng.standard_normal((samples, problem.n_uavs))
        return b.to_uav_order(action_to_levels(x))

    levels = fly(env, noisy).levels
    best, best_obj, n_ok = None, -np.inf, 0
    for k in range(samples):
        ev = problem.evaluate(levels[:, k, :])
        if ev.feasible:
            n_ok += 1
            if ev.objective > best_obj:
                best, best_obj = levels[:, k, :].copy(), ev.objective
    return best, float(best_obj), n_ok


class FamilyMismatchError(ScenarioMismatchError):
    """A generalist asked to plan a scenario outside its family."""

    def __init__(self, model_dir: str | Path, differences: list[str]):
        self.model_dir, self.differences, self.preset = str(model_dir), differences, None
        UavTwinError.__init__(
            self,
            f"{model_dir}: the scenario is outside the model's family ({', '.join(differences)}); train "
            "a model whose family holds it with 'uav-twin train --family FAMILY.toml --out DIR' (or one "
            "for this scenario alone with 'uav-twin train --scenario FILE --out DIR'), then plan with "
            "'--model DIR'",
        )


def check_fits(problem: P3Problem, meta: ModelMeta, model_dir: str | Path) -> None:
    """Raise a one-line error where the model was trained for another fleet, day or scenario
    (a generalist: where the scenario or its start batteries lie outside its family)."""
    if meta.family is not None:
        from uav_twin.policies.family.spec import Family

        outside = Family.from_dict(meta.family, source=str(model_dir)).outside(
            problem.scenario, problem.initial_wh
        )
        if outside:
            raise FamilyMismatchError(model_dir, outside)
        return
    if meta.scenario is not None:
        diffs = scenario_differences(meta.scenario, problem.scenario)
        if diffs:
            preset = next((name for name, c in PRESETS.items() if c == meta.config), None)
            raise ScenarioMismatchError(model_dir, diffs, preset=preset)
    if meta.n_uavs != problem.n_uavs or meta.n_hours != problem.n_hours:
        raise UavTwinError(
            f"{model_dir}: model was trained for N = {meta.n_uavs}, {meta.n_hours} h; the fleet has "
            f"N = {problem.n_uavs}, {problem.n_hours} h "
            f"(train one with 'uav-twin train --uavs {problem.n_uavs}')"
        )


def planning_actor(problem: P3Problem, model_dir: str | Path) -> tuple[ActFn, ModelMeta]:
    """The model at ``model_dir`` as ``problem``'s actor (a generalist's conditioned on it) and its
    meta; a one-line :class:`UavTwinError` where it does not fit (:func:`check_fits`)."""
    mu, meta = load_actor(model_dir)
    check_fits(problem, meta, model_dir)
    act = torch_act_fn(mu)
    if meta.family is not None:  # a generalist: the conditioned actor, seen as this problem's actor
        from uav_twin.policies.family.features import conditioned_act_fn
        from uav_twin.policies.family.spec import Family

        act = conditioned_act_fn(act, Family.from_dict(meta.family, source=str(model_dir)), problem)
    return act, meta


def _refine(
    problem: P3Problem, act: ActFn, sched: NDArray[np.int64], repair: str, order: str, info: dict[str, Any]
) -> NDArray[np.int64]:
    """The actor's day improved by fortified rollout with the actor as base (never worse)."""
    import torch as th

    from uav_twin.policies.rollout import rollout_schedule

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
    return res.schedule if res.objective > (ev.objective if ev.feasible else -np.inf) else sched


def _fallback(
    problem: P3Problem, act: ActFn, sched: NDArray[np.int64], mode: Repair, order: str, info: dict[str, Any]
) -> NDArray[np.int64]:
    """Where the repaired day breaks C3.1 / C3.2: the raw actor's day where that one keeps them,
    else the day flown through the planning shield (:mod:`policies.p3.shield`) where that one
    does; else ``sched``.  ``info`` records which ('repair' 'none' / ``shielded_hours``)."""
    raw = rollout(problem, act, repair="none", order=order)
    if problem.evaluate(raw).feasible:  # the repair broke a day the actor flies feasibly
        info["repair"], info["repaired_infeasible"] = "none", True
        return raw
    flight = base_flight(problem, actor_base(act), mode, order, shield=True)
    if problem.evaluate(flight.levels[:, 0]).feasible:
        info["repaired_infeasible"] = True
        info["shielded_hours"] = [int(t) for t in np.flatnonzero(flight.shielded[:, 0])]
        return flight.levels[:, 0]
    return sched


def ddpg_schedule(
    problem: P3Problem,
    model_dir: str | Path,
    *,
    repair: Repair | None = None,
    samples: int = 0,
    seed: int = 0,
    refine: bool = False,
) -> tuple[NDArray[np.int64], dict[str, Any]]:
    """Plan with a trained actor; ``repair`` applies the env's repair layer.

    ``repair=None`` (default): the mode the model was trained with ('floor' for a model trained
    without one: a raw actor still plans repaired), or the raw actor's day where only that one
    keeps C3.1 and C3.2 (``info["repair"]`` 'none', ``info["repaired_infeasible"]``), else the day
    through the planning shield where that one keeps them (``info["shielded_hours"]``); False: the
    raw actor; True / 'floor' / 'promote': that mode.  ``samples = K > 0`` (a stated search trick,
    not the paper): also K noisy days of the actor through the planning shield, at the scales of
    :data:`NOISE_STDS`, keeping the best feasible plan by the evaluator (the deterministic one
    included; ``info["alternatives"]`` holds the runner-up day, ``info["sample_kept"]`` which
    won).  ``refine=True`` (decision-time planning, not the paper): the day is then improved by
    fortified rollout with the actor as its base policy (:mod:`policies.rollout`); the actor's own
    day is kept in ``info["actor_objective"]``.  A model trained for another scenario raises
    :class:`ScenarioMismatchError` naming the fields that differ.
    """
    act, meta = planning_actor(problem, model_dir)
    trained = "floor" if meta.config.repair == "none" else meta.config.repair  # a raw model plans repaired
    mode = repair_mode(trained if repair is None else repair)
    order = meta.config.order
    sched = rollout(problem, act, repair=mode, order=order)
    info: dict[str, Any] = {
        "model": str(model_dir),
        "learner": meta.learner,
        "repair": mode,
        "order": order,
        "trained_episodes": meta.episodes,
        "generalist": meta.family is not None,
    }
    if repair is None and mode != "none" and not problem.evaluate(sched).feasible:
        sched = _fallback(problem, act, sched, mode, order, info)
    if samples > 0:
        ev = problem.evaluate(sched)
        det = ev.objective if ev.feasible else -np.inf
        cand, obj, n_ok = sample_rollouts(
            problem, act, samples=samples, seed=seed, repair=mode, order=order, shield=mode != "none"
        )
        kept = cand is not None and obj > det
        info.update(
            samples=samples,
            feasible_samples=n_ok,
            deterministic_objective=float(ev.objective),
            best_sample_objective=float(obj) if cand is not None else None,
            sample_kept=bool(kept),
        )
        if cand is not None:  # the runner-up, for a later improvement of both (planners.make_schedule)
            info["alternatives"] = [sched if kept else cand]
        if kept:
            sched = cand
    if refine:
        sched = _refine(problem, act, sched, mode, order, info)
    return sched, info
