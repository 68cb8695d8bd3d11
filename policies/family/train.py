"""Training a generalist: the paper's DDPG on :class:`~uav_twin.policies.family.env.FamilyVecEnv`
(each day a member drawn from the family, seeded), the conditioned actor kept where it scores best
on a fixed, seeded validation set of members.

Output folder::

    episodes.csv        episode, return (unscaled reward), noise variance, wall s
    eval.csv            episode, wall s, mean objective (repaired), feasible members (repaired, raw)
    actor.pt, meta.json the planning model (``meta.family``: the family), see policies.actor.model
    validation.json     the validation members' seeds

``warm_start="greedy"`` first clones the greedy baseline's days, through the training repair, on
drawn members (behaviour cloning, a stated option, not the paper) and fits the critic to their
transitions with the actor held still.  The evaluations plan through the training repair ('floor'
for a model trained without one), as ``plan --policy ddpg`` does.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from uav_twin.policies.actor.model import ModelMeta, save_actor
from uav_twin.policies.actor.plan import rollout, torch_act_fn
from uav_twin.policies.actor.run import TrainRun
from uav_twin.policies.actor.warm import clone_actor, fit_critic
from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.ddpg.agent import ClippedDDPG, DecayingGaussianNoise
from uav_twin.policies.ddpg.config import DDPGConfig
from uav_twin.policies.family.env import FamilyDraws, FamilyVecEnv
from uav_twin.policies.family.features import Conditioner, conditioned_act_fn, present_flags
from uav_twin.policies.family.spec import Family
from uav_twin.policies.greedy import greedy_levels
from uav_twin.policies.p3.env import P3Batch, Repair, level_to_action
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.io import atomic_write_text
from uav_twin.twin.model.mapping import ServiceMap

VALIDATION_SEED = 7_000_000  # the validation members' stream, apart from any training seed


def evaluate_members(
    mu: Any, family: Family, problems: list[P3Problem], repair: Repair = "floor"
) -> dict[str, float]:
    """The deterministic actor on each member: mean objective of the days through ``repair``, how
    many of them and of the raw actor's days keep C3.1 and C3.2."""
    was = mu.training
    mu.eval()
    act = torch_act_fn(mu)
    objs, ok_rep, ok_raw = [], 0, 0
    for p in problems:
        fn = conditioned_act_fn(act, family, p)
        ev = p.evaluate(rollout(p, fn, repair=repair, order="battery"))
        objs.append(ev.objective)
        ok_rep += int(ev.feasible)
        ok_raw += int(p.evaluate(rollout(p, fn, repair="none", order="battery")).feasible)
    mu.train(was)
    return {"objective": float(np.mean(objs)), "feasible_repair": ok_rep, "feasible_raw": ok_raw}


def _demonstrations(
    model: ClippedDDPG, env: FamilyVecEnv, episodes: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy days on drawn members (floor repair, battery order): their transitions go into the
    buffer (applied level centres, 0 in empty slots); returns (conditioned states, greedy level
    centres) for cloning."""
    draws = FamilyDraws(env.family, env.draws.mapping, seed + 4242, feasible_only=True)
    S = env.family.n_max
    X, Y, trans = [], [], []
    for _ in range(episodes):
        p = draws.problem()
        b = P3Batch(p, 1, repair=env.repair_mode, order="battery")
        cond = Conditioner(env.family, p)
        obs = cond(b.obs())
        for t in range(p.n_hours):
            lv = greedy_levels(p, t, b.prev, b.e)
            perm, e0, prev0 = b.slots(), b.e.copy(), b.prev.copy()
            r, comps = b.step_levels(lv)
            nxt = cond(b.obs())
            slot_lv = np.take_along_axis(comps["levels"], perm, axis=1)
            applied = np.zeros((1, S), dtype=np.float32)
            applied[:, : p.n_uavs] = level_to_action(slot_lv)
            reward = (r * env.reward_scale).astype(np.float32)
            trans.append((obs, nxt, applied, reward, np.array([t == p.n_hours - 1])))
            X.append(obs)
            Y.append(_canonical_centres(e0, prev0, perm, slot_lv, S))
            obs = nxt
    n = model.buffer.n_envs  # the buffer takes one row per env at a time
    for k in range(0, len(trans) - n + 1, n):
        parts = [np.concatenate(col) for col in zip(*trans[k : k + n], strict=True)]
        model.buffer.add(*parts, [{} for _ in range(n)])
    return np.concatenate(X), np.concatenate(Y)


def _teacher_centres(p: P3Problem, b: P3Batch, repair: Repair, S: int) -> np.ndarray:
    """[1, S]: greedy's levels from ``b``'s state, through ``repair``, as level centres in ``b``'s
    slots (0 in the empty slots): what the teacher of the greedy warm start does there."""
    tb = P3Batch(p, 1, repair=repair, order="battery")
    tb.t, tb.e, tb.prev = b.t, b.e.copy(), b.prev.copy()
    _, comps = tb.step_levels(greedy_levels(p, b.t, b.prev, b.e))
    perm = b.slots()
    return _canonical_centres(b.e, b.prev, perm, np.take_along_axis(comps["levels"], perm, axis=1), S)


#: where UAVs in the same state are given different levels, the order their slots take them in
_CANONICAL_RANK = np.array([2, 0, 1])  # ground last, serving first, then charging (by level 0, 1, 2)


def _canonical_centres(
    e: np.ndarray, prev: np.ndarray, perm: np.ndarray, levels: np.ndarray, S: int
) -> np.ndarray:
    """[1, S] level centres of ``levels`` [1, N] (in the slots ``perm`` of UAV batteries ``e`` and
    levels ``prev`` [1, N]), the empty slots 0, with the levels of UAVs in the same state (equal
    battery to 1e-9 Wh and level: interchangeable) sorted serving, charging, ground within their run
    of slots.  The teacher picks among such UAVs by index, which the actor cannot see: the day is the
    same up to which of them is which, and the actor learns one label per state instead of their mean."""
    key_e = np.round(np.take_along_axis(e, perm, axis=1)[0], 9)
    key_l = np.take_along_axis(prev, perm, axis=1)[0]
    lv = np.asarray(levels[0]).copy()
    start = 0
    for j in range(1, lv.size + 1):
        if j == lv.size or key_e[j] != key_e[start] or key_l[j] != key_l[start]:
            run = lv[start:j]
            lv[start:j] = run[np.argsort(_CANONICAL_RANK[run], kind="stable")]
            start = j
    y = np.zeros((1, S), dtype=np.float32)
    y[:, : lv.size] = level_to_action(lv)
    return y


def _actor_visits(mu: Any, env: FamilyVecEnv, days: int, draws: FamilyDraws) -> tuple[np.ndarray, np.ndarray]:
    """DAgger's data: the states the deterministic actor visits on ``days`` drawn members (through
    the env's repair), each labelled with the teacher's level centres there."""
    import torch as th

    X, Y = [], []
    was = mu.training
    mu.eval()
    for _ in range(days):
        p = draws.problem()
        b = P3Batch(p, 1, repair=env.repair_mode, order="battery")
        cond = Conditioner(env.family, p)
        for _t in range(p.n_hours):
            o = cond(b.obs())
            X.append(o)
            Y.append(_teacher_centres(p, b, env.repair_mode, env.family.n_max))  # type: ignore[arg-type]
            with th.no_grad():
                b.step(mu(th.as_tensor(o)).numpy()[:, : p.n_uavs])
    mu.train(was)
    return np.concatenate(X), np.concatenate(Y)


def clone_greedy(
    model: ClippedDDPG,
    env: FamilyVecEnv,
    *,
    episodes: int,
    steps: int,
    critic_steps: int,
    seed: int,
    dagger_rounds: int = 0,
) -> dict:
    """Behaviour cloning of greedy days (MSE on the level centres of the fleet's slots, Adam 1e-3,
    batches of the learner's ``batch_size``); then ``dagger_rounds`` rounds of DAgger (Ross et al., 2011): the
    actor flies ``episodes`` more drawn members, the teacher labels each state it visits, and the
    actor is fitted again on everything gathered; then ``critic_steps`` critic updates on the
    demonstrations' transitions with the actor held still.  Each label sorts the levels of
    interchangeable UAVs (:func:`_canonical_centres`)."""
    t0 = time.perf_counter()
    X, Y = _demonstrations(model, env, episodes, seed)
    draws = FamilyDraws(env.family, env.draws.mapping, seed + 5353, feasible_only=True)
    rounds = []
    for r in range(dagger_rounds + 1):
        present = present_flags(X, env.family.n_max)
        loss = clone_actor(model, X, Y, steps=steps, batch=model.batch_size, seed=seed + r, mask=present)
        rounds.append({"states": float(X.shape[0]), "bc_loss": loss, "wall_s": time.perf_counter() - t0})
        if r < dagger_rounds:
            Xr, Yr = _actor_visits(model.actor.mu, env, episodes, draws)
            X, Y = np.concatenate([X, Xr]), np.concatenate([Y, Yr])
    fit_critic(model, critic_steps)
    return {
        "demo_states": float(rounds[0]["states"]),
        "states": float(X.shape[0]),
        "bc_loss": rounds[-1]["bc_loss"],
        "dagger": rounds[1:],
        "warm_s": time.perf_counter() - t0,
    }


def check_family_config(config: DDPGConfig) -> None:
    """A generalist trains with the paper's DDPG learner in the battery order, from no warm start or the
    greedy one (one line otherwise)."""
    if config.NAME != "ddpg":
        raise UavTwinError(
            f"--family trains the ddpg learner (its {config.NAME} options model one scenario): "
            "use --preset table-ii with --family"
        )
    if config.dagger_rounds and config.warm_start != "greedy":
        raise UavTwinError("--dagger-rounds refines the greedy warm start: add --warm-start greedy")
    if config.start_battery == "steady":
        raise UavTwinError(
            "--start-battery steady trains for one scenario's steady state (train --scenario FILE "
            "--start-battery steady); a generalist draws its start batteries from the family"
        )
    if config.warm_start in ("rollout", "generalist", "best"):
        raise UavTwinError(
            f"--warm-start {config.warm_start} clones one scenario's day: use --warm-start greedy "
            "with --family"
        )


def train_family(
    family: Family,
    mapping: ServiceMap,
    out_dir: str | Path,
    config: DDPGConfig,
    run: TrainRun | None = None,
    *,
    validation: int = 8,
    clone_batches: int = 16,
    clone_steps: int = 1500,
    critic_steps: int | None = None,
) -> dict[str, Any]:
    """Train a generalist over ``family`` into ``out_dir`` for ``run.episodes`` days or
    ``run.time_limit_s``; the kept actor is the one with the most feasible repaired days on the
    ``validation`` members, then the highest mean objective.  The order is always 'battery'.  The
    greedy warm start clones ``clone_batches x n_envs`` greedy days with ``clone_steps`` updates,
    then fits the critic with ``critic_steps`` (default ``clone_steps``)."""
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback

    check_family_config(config)
    run = run or TrainRun()
    config = config.replace(order="battery")
    th.set_num_threads(max(1, min(2, run.threads)))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    env = FamilyVecEnv(
        family, mapping, config.n_envs, repair=config.repair, reward_scale=config.reward_scale,
        order="battery", seed=run.seed,
    )  # fmt: skip
    model = ClippedDDPG.from_config(env, config, seed=run.seed)
    c = config
    model.action_noise = DecayingGaussianNoise(
        env.num_envs, family.n_max, c.noise_var, c.noise_decay, c.noise_var_min, seed=run.seed
    )
    warm = None
    if c.warm_start == "greedy":
        warm = clone_greedy(
            model,
            env,
            episodes=clone_batches * config.n_envs,
            steps=clone_steps,
            critic_steps=clone_steps if critic_steps is None else critic_steps,
            seed=run.seed,
            dagger_rounds=c.dagger_rounds,
        )
    plan_repair: Repair = "floor" if config.repair == "none" else config.repair  # type: ignore[assignment]
    vdraws = FamilyDraws(family, mapping, VALIDATION_SEED + run.seed, feasible_only=True)
    members = [vdraws.problem() for _ in range(validation)]
    (out / "episodes.csv").write_text("episode,return,noise_var,wall_s\n")
    (out / "eval.csv").write_text("episode,wall_s,objective_repair,feasible_repair,feasible_raw\n")
    state: dict[str, Any] = {"best": None, "episodes": 0}

    def keep(episodes: int) -> None:
        wall = time.perf_counter() - t0
        res = evaluate_members(model.actor.mu, family, members, plan_repair)
        with (out / "eval.csv").open("a") as fh:
            fh.write(
                f"{episodes},{wall:.2f},{res['objective']:.4f},{res['feasible_repair']},{res['feasible_raw']}\n"
            )
        score = (res["feasible_repair"], res["feasible_raw"], res["objective"])
        if state["best"] is None or score > tuple(state["best"]["score"]):
            state["best"] = {"score": list(score), "episode": episodes, "members": validation, **res}
            meta = ModelMeta(
                config=config, n_uavs=family.n_max, n_hours=members[0].n_hours, seed=run.seed,
                episodes=episodes, wall_s=wall, eval=res, family=family.to_dict(),
            )  # fmt: skip
            save_actor(out, model.actor.mu, meta)

    class Progress(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.done = 0
            self.next_eval = run.eval_every

        def _on_step(self) -> bool:
            rets = env.last_returns
            if rets.size == 0:
                return True
            noise = model.action_noise
            var = float(getattr(noise, "var", 0.0))
            wall = time.perf_counter() - t0
            with (out / "episodes.csv").open("a") as fh:
                for r in rets:
                    self.done += 1
                    fh.write(f"{self.done},{r:.4f},{var:.5f},{wall:.2f}\n")
            if self.done >= self.next_eval:
                self.next_eval += run.eval_every
                keep(self.done)
            if self.done >= run.episodes:
                return False
            return not (run.time_limit_s is not None and wall > run.time_limit_s)

    keep(0)
    cb = Progress()
    steps = run.episodes * env.n_hours + config.n_envs * env.n_hours
    model.learn(steps, callback=cb, progress_bar=False)
    if cb.done > 0 and cb.done % run.eval_every:
        keep(cb.done)
    atomic_write_text(
        out / "validation.json",
        json.dumps({"seed": VALIDATION_SEED + run.seed, "members": validation}) + "\n",
    )
    return {
        "episodes": cb.done,
        "wall_s": time.perf_counter() - t0,
        "best": state["best"],
        "warm": warm,
        "validation": validation,
    }
