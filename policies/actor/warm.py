"""The warm starts (stated options, not the paper): ``warm_start="greedy"`` clones the greedy
baseline's days; ``warm_start="rollout"``, ``"generalist"`` and ``"best"`` clone one day (the
rollout planner's, the shipped generalist's, the better of the two) and make it the day
self-imitation starts from."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.ddpg.agent import ClippedDDPG
from uav_twin.policies.exchange import ExchangeResult, exchange_schedule
from uav_twin.policies.greedy import greedy_levels
from uav_twin.policies.p3.env import P3Batch, level_to_action
from uav_twin.policies.p3.vecenv import KeptDay, P3VecEnv
from uav_twin.twin.model.errors import UavTwinError


def _noisy_days(
    model: ClippedDDPG,
    problem: P3Problem,
    env: P3VecEnv,
    teacher: Any,
    episodes: int,
    eps: float,
    rng: np.random.Generator,
    *,
    clean_row0: bool = False,
) -> tuple[np.ndarray, np.ndarray, KeptDay]:
    """``episodes`` days (``env.num_envs`` at a time) of ``teacher(batch, t)`` (levels [B, N] in UAV
    order) through the env's repair and order, each level replaced by a random one with probability
    ``eps`` (not in row 0 where ``clean_row0``); their transitions go into the buffer.  Returns the
    states, the teacher's level centres there (in the agent's slots) and row 0's first day as flown
    (states, applied level centres, the evaluator's objective)."""
    n, T = env.num_envs, problem.n_hours
    batch = P3Batch(problem, n, repair=env.repair_mode, order=env.order)
    rb, chosen = model.buffer, model.config.store_action == "chosen"
    X, Y = [], []
    obs_day = np.zeros((T, env.observation_space.shape[0]), dtype=np.float32)
    act_day = np.zeros((T, problem.n_uavs), dtype=np.float32)
    objective = 0.0
    for ep in range(max(1, episodes // n)):
        obs = batch.reset()
        for t in range(T):
            lv = np.take_along_axis(teacher(batch, t), batch.slots(), axis=1)
            noisy = np.where(rng.random(lv.shape) < eps, rng.integers(0, 3, lv.shape), lv)
            if clean_row0:
                noisy[0] = lv[0]
            nxt, r, done, comps = batch.step(level_to_action(noisy))
            X.append(obs)
            Y.append(level_to_action(lv))
            if ep == 0:
                obs_day[t], act_day[t] = obs[0], level_to_action(comps["agent_levels"][0])
                objective += float(comps["objective"][0])
            stored = level_to_action(noisy if chosen else comps["agent_levels"])
            rb.add(obs, nxt, stored, (r * env.reward_scale).astype(np.float32),
                   np.full(n, bool(done)), [{} for _ in range(n)])  # fmt: skip
            obs = nxt
    return np.concatenate(X), np.concatenate(Y), KeptDay(objective, obs_day, act_day)


def warm_start_greedy(
    model: ClippedDDPG,
    problem: P3Problem,
    env: P3VecEnv,
    *,
    episodes: int = 320,
    eps: float = 0.15,
    bc_steps: int = 1500,
    critic_steps: int = 1000,
    seed: int = 0,
) -> dict[str, float]:
    """Warm start from the greedy baseline.

    1. Demonstrations: ``episodes`` noisy greedy days (each UAV's level replaced by a random one
       with probability ``eps``); their transitions (applied actions) go into the replay buffer.
    2. Behaviour cloning: the actor regresses the greedy level centres on the visited states
       (MSE, Adam 1e-3, batches of 512); the target actor is copied from it.
    3. Policy evaluation: ``critic_steps`` critic updates with the actor frozen.
    Then the learner (from its noise's start value) takes over.
    """
    t0 = time.perf_counter()

    def greedy(b: P3Batch, t: int) -> np.ndarray:
        return greedy_levels(problem, t, b.prev, b.e)

    rng = np.random.default_rng(seed + 12345)
    X, Y, _ = _noisy_days(model, problem, env, greedy, episodes, eps, rng)
    loss = clone_then_evaluate(
        model, X, Y, bc_steps=bc_steps, critic_steps=critic_steps, batch=512, seed=seed
    )
    return {
        "demo_transitions": float(X.shape[0]),
        "bc_loss": loss,
        "warm_s": time.perf_counter() - t0,
    }


def warm_start_rollout(
    model: ClippedDDPG, problem: P3Problem, env: P3VecEnv, *, seed: int = 0, **kw: Any
) -> dict[str, float]:
    """Warm start from the rollout planner's day (``plan --policy rollout``: fortified rollout from
    three greedy bases, seconds at N = 15-24) by :func:`warm_start_day`.  Where the rollout planner
    finds no feasible day, the greedy warm start's cloning instead."""
    t0 = time.perf_counter()
    day = _rollout_day(problem)
    if day is None:
        return {**warm_start_greedy(model, problem, env, seed=seed, **kw), "rollout_objective": float("nan")}
    rollout_s = time.perf_counter() - t0
    info = warm_start_day(model, problem, env, day, seed=seed, **kw)
    return {"rollout_objective": info.pop("day_objective"), "rollout_s": rollout_s, **info,
            "warm_s": time.perf_counter() - t0}  # fmt: skip


def _rollout_day(problem: P3Problem) -> np.ndarray | None:
    """The rollout planner's day (the best of its greedy starts), or None where none is feasible."""
    from uav_twin.policies.rollout.fortified import best_of_greedy_starts

    k, runs = best_of_greedy_starts(problem)
    return runs[k].schedule if runs[k].feasible else None


def warm_start_generalist(
    model: ClippedDDPG, problem: P3Problem, env: P3VecEnv, *, seed: int = 0, **kw: Any
) -> dict[str, float]:
    """Warm start from the shipped generalist's day (``plan --policy ddpg --model family``: the
    family actor conditioned on this scenario, through its repair, milliseconds) by
    :func:`warm_start_day`: the one-scenario actor starts where the generalist plans and training
    goes on from there (``train_actor`` refuses a scenario outside the generalist's family first,
    :func:`check_generalist_fits`).  Where the generalist's day is infeasible, greedy's day through
    the generalist's repair (promote-rollout) is the day (``generalist_day`` 0 instead of 1); where
    that is infeasible too, the greedy warm start's cloning."""
    from uav_twin.policies.actor.plan import ddpg_schedule
    from uav_twin.policies.p3.day import base_day, greedy_base
    from uav_twin.policies.planners import FAMILY_DDPG_MODEL

    t0 = time.perf_counter()
    day, _ = ddpg_schedule(problem, FAMILY_DDPG_MODEL)  # its family check raises outside the family
    plan_s = time.perf_counter() - t0
    source = 1.0
    if not problem.evaluate(day).feasible:  # greedy through the generalist's own repair instead
        day, source = base_day(problem, greedy_base(problem), "promote-rollout", "battery"), 0.0
    if not problem.evaluate(day).feasible:
        return {
            **warm_start_greedy(model, problem, env, seed=seed, **kw),
            "generalist_objective": float("nan"),
        }
    info = warm_start_day(model, problem, env, day, seed=seed, **kw)
    return {"generalist_objective": info.pop("day_objective"), "generalist_day": source,
            "generalist_s": plan_s, **info, "warm_s": time.perf_counter() - t0}  # fmt: skip


def warm_start_best(
    model: ClippedDDPG, problem: P3Problem, env: P3VecEnv, *, seed: int = 0, **kw: Any
) -> dict[str, float]:
    """Warm start from the better of two days by :func:`warm_start_day`: the rollout planner's
    (as :func:`warm_start_rollout`) and, where the shipped generalist's family holds the scenario,
    the generalist's (as :func:`warm_start_generalist`), each first improved by pairwise exchange
    as the env flies it.  ``rollout_candidate`` and ``generalist_candidate`` are the two improved
    days' objectives (NaN: none, or infeasible), ``best_objective`` the kept one's.  Where neither is
    feasible, the greedy warm start's cloning."""
    from uav_twin.policies.actor.plan import ddpg_schedule

    t0 = time.perf_counter()
    days = {"rollout": _rollout_day(problem)}
    try:
        generalist = check_generalist_fits(problem)
    except UavTwinError:  # outside the generalist's family: the rollout day alone
        generalist = None
    if generalist is not None:
        days["generalist"] = ddpg_schedule(problem, generalist)[0]
    better = {
        name: _exchanged(problem, env, d)
        for name, d in days.items()
        if d is not None and problem.evaluate(d).feasible
    }
    cands = {
        f"{n}_candidate": better[n].objective if n in better else float("nan")
        for n in ("rollout", "generalist")
    }
    if not better:
        return {
            **warm_start_greedy(model, problem, env, seed=seed, **kw),
            "best_objective": float("nan"),
            **cands,
        }
    name = max(better, key=lambda n: better[n].objective)
    info = warm_start_day(model, problem, env, days[name], seed=seed, improved=better[name], **kw)
    return {"best_objective": info.pop("day_objective"), **cands, **info,
            "warm_s": time.perf_counter() - t0}  # fmt: skip


def check_generalist_fits(problem: P3Problem) -> Any:
    """The shipped generalist's folder, where its family holds ``problem`` (scenario and start
    batteries); else one line naming the parameters outside and the other warm starts."""
    from uav_twin.policies.actor.model import load_meta
    from uav_twin.policies.actor.plan import FamilyMismatchError, check_fits
    from uav_twin.policies.planners import FAMILY_DDPG_MODEL

    try:
        check_fits(problem, load_meta(FAMILY_DDPG_MODEL), FAMILY_DDPG_MODEL)
    except FamilyMismatchError as err:
        raise UavTwinError(
            "--warm-start generalist starts from the shipped generalist's day, and the scenario is "
            f"outside its family ({', '.join(err.differences)}): use --warm-start rollout or greedy"
        ) from None
    return FAMILY_DDPG_MODEL


def warm_start_day(
    model: ClippedDDPG,
    problem: P3Problem,
    env: P3VecEnv,
    day: np.ndarray,
    *,
    episodes: int = 320,
    eps: float = 0.15,
    bc_steps: int = 1500,
    critic_steps: int = 1000,
    seed: int = 0,
    improved: ExchangeResult | None = None,
) -> dict[str, float]:
    """Warm start from one feasible day (levels [T, N] in UAV order).

    0. The day is first improved by pairwise exchange (:mod:`policies.exchange`: which UAV flies
       which part of it, the hourly counts kept; seconds), keeping only moves the env's repair
       flies as they are (``improved``: that search's result for ``day``, already run);
       ``day_objective`` is the improved day's, ``exchange_gain`` what the exchange added.
    1. The day and ``episodes`` noisy copies of it (as :func:`warm_start_greedy`) go into the buffer.
    2. Behaviour cloning of the actor on the day's states until it picks the day's level in every
       slot and hour with a margin (so that its raw day is the day; at most ``bc_steps`` x 4
       full-batch steps), the target actor copied, then ``critic_steps`` critic updates with the
       actor held still.
    3. The day becomes the env's kept day: self-imitation (``sil_weight``) pulls the actor to it,
       and the return-then-explore episodes search around it, until a training day beats it.
    """
    polished = improved if improved is not None else _exchanged(problem, env, day)
    day = polished.schedule
    rng = np.random.default_rng(seed + 54321)
    _, _, kept = _noisy_days(
        model,
        problem,
        env,
        lambda b, t: np.broadcast_to(day[t], b.e.shape),
        episodes,
        eps,
        rng,
        clean_row0=True,
    )
    steps, loss = _clone_day(model.actor.mu, kept, bc_steps)
    model.actor_target.load_state_dict(model.actor.state_dict())
    fit_critic(model, critic_steps)
    env.kept_day = kept
    return {
        "day_objective": kept.objective,
        "exchange_gain": polished.objective - polished.start_objective,
        "demo_transitions": float(model.buffer.pos * env.num_envs),
        "bc_steps": float(steps),
        "bc_loss": loss,
    }


def _exchanged(problem: P3Problem, env: P3VecEnv, day: np.ndarray) -> ExchangeResult:
    """``day`` improved by pairwise exchange, keeping the moves ``env``'s repair flies as they are."""
    return exchange_schedule(problem, day, flown=lambda d: flown_day(problem, env.repair_mode, d))


def flown_day(problem: P3Problem, repair: str, day: np.ndarray) -> np.ndarray:
    """The levels [T, N] (UAV order) a training env with ``repair`` flies when asked for ``day``."""
    from uav_twin.policies.p3.day import fly

    b = P3Batch(problem, 1, repair=repair, order="battery")
    b.reset()
    return fly(b, lambda bb: np.broadcast_to(day[bb.t], bb.e.shape)).levels[:, 0]


def _clone_day(mu: Any, day: KeptDay, bc_steps: int) -> tuple[int, float]:
    """Full-batch cloning (MSE, Adam 1e-3) of ``day``'s level centres on its states, at least
    ``bc_steps`` steps and on until every slot's action lies within 1/6 of its level's centre, half
    way to the next level (at most 4 x ``bc_steps``); returns (steps taken, last loss)."""
    import torch as th

    X, Y = th.as_tensor(day.obs), th.as_tensor(day.centres)
    opt = th.optim.Adam(mu.parameters(), lr=1e-3)
    step, loss = 0, th.tensor(0.0)
    while step < 4 * bc_steps:
        loss = th.nn.functional.mse_loss(mu(X), Y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        if step >= bc_steps and step % 100 == 0:
            with th.no_grad():
                if float((mu(X) - Y).abs().max()) < 1.0 / 6.0:
                    break
    return step, float(loss.item())


def clone_actor(
    model: ClippedDDPG, X: Any, Y: Any, *, steps: int, batch: int, seed: int, mask: Any = None
) -> float:
    """Behaviour cloning of the actor on states ``X`` -> actions ``Y`` (MSE, Adam 1e-3, ``batch``
    samples a step), the target actor copied from it; ``mask`` (like ``Y``, 0 or 1) keeps only the
    actions it marks in the loss (a generalist's empty slots, whose actions are dropped).  Returns
    the last cloning loss."""
    import torch as th

    Xa, Ya = th.as_tensor(X), th.as_tensor(Y)
    Ma = None if mask is None else th.as_tensor(mask, dtype=Ya.dtype)
    mu = model.actor.mu
    opt = th.optim.Adam(mu.parameters(), lr=1e-3)
    g = th.Generator().manual_seed(seed)
    loss = th.tensor(0.0)
    for _ in range(steps):
        idx = th.randint(0, Xa.shape[0], (batch,), generator=g)
        if Ma is None:
            loss = th.nn.functional.mse_loss(mu(Xa[idx]), Ya[idx])
        else:
            m = Ma[idx]
            loss = (((mu(Xa[idx]) - Ya[idx]) ** 2) * m).sum() / m.sum().clamp(min=1.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.actor_target.load_state_dict(model.actor.state_dict())
    return float(loss.item())


def fit_critic(model: ClippedDDPG, steps: int) -> None:
    """``steps`` critic updates with the actor held still, on what the buffer holds."""
    from stable_baselines3.common.logger import Logger

    if steps > 0:
        model.set_logger(Logger(folder=None, output_formats=[]))
        model.train_critic(steps, model.batch_size)


def clone_then_evaluate(
    model: ClippedDDPG, X: Any, Y: Any, *, bc_steps: int, critic_steps: int, batch: int, seed: int
) -> float:
    """:func:`clone_actor`, then :func:`fit_critic`.  Returns the last cloning loss."""
    loss = clone_actor(model, X, Y, steps=bc_steps, batch=batch, seed=seed)
    fit_critic(model, critic_steps)
    return loss
