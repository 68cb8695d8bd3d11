"""Training a P3 actor with either learner: progress bar, periodic true-objective evaluation, CSV
logs, resumable checkpoints, the model folder and ``convergence.png`` (paper Fig. 3).

Output folder::

    episodes.csv     episode, return (unscaled reward), noise variance, wall s
    eval.csv         episode, objective (twin.model.evaluate) with and without repair, feasible flags
    checkpoint/      model.zip (SB3 agent incl. optimiser and noise state), replay.npz, state.json
    actor.pt, meta.json   the planning model (best evaluated actor), see policies.actor.model
    model.zip        the last SB3 agent
    references.json  the exact optimum and greedy's objective of the training problem
    convergence.png  episode return, moving mean over 300 episodes with its 95 % interval; below it the
                     evaluations' objective against the exact optimum and greedy
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from uav_twin.policies.actor.learners import agent_class, config_from_dict
from uav_twin.policies.actor.model import ModelMeta, save_actor
from uav_twin.policies.actor.plan import rollout, torch_act_fn
from uav_twin.policies.actor.run import TrainRun
from uav_twin.policies.actor.warm import (
    warm_start_best,
    warm_start_generalist,
    warm_start_greedy,
    warm_start_rollout,
)
from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.ddpg.agent import ClippedDDPG
from uav_twin.policies.ddpg.config import DDPGConfig
from uav_twin.policies.p3.vecenv import KeptDay, P3VecEnv
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.io import atomic_write_text

#: each warm start's function (``warm_start = "none"``: none)
WARM_STARTS = {
    "greedy": warm_start_greedy,
    "rollout": warm_start_rollout,
    "generalist": warm_start_generalist,
    "best": warm_start_best,
}
EVAL_HEADER = "episode,wall_s,objective_repair,feasible_repair,objective_raw,feasible_raw\n"


def evaluate_actor(problem: P3Problem, mu: Any, repair: str, order: str) -> dict[str, Any]:
    """Objective of the deterministic actor with the training repair ('repair'; 'floor' for a
    model trained without one) and without ('raw')."""
    was = mu.training
    mu.eval()
    act = torch_act_fn(mu)
    out: dict[str, Any] = {}
    for tag, rep in (("repair", repair if repair != "none" else "floor"), ("raw", "none")):
        ev = problem.evaluate(rollout(problem, act, repair=rep, order=order))
        out[f"objective_{tag}"] = float(ev.objective)
        out[f"feasible_{tag}"] = bool(ev.feasible)
    mu.train(was)
    return out


def save_replay(model: ClippedDDPG, env: P3VecEnv, path: Path) -> None:
    """The replay buffer and the env's kept day (self-imitation's) as one ``.npz``."""
    rb = model.buffer
    n = rb.buffer_size if rb.full else rb.pos
    keys = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
    arrays = {k: getattr(rb, k)[:n] for k in keys}
    kept = env.kept_day
    if kept is not None:
        arrays.update(best_obj=np.array(kept.objective), best_obs=kept.obs, best_act=kept.centres)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, pos=np.array(rb.pos), full=np.array(rb.full), **arrays)
    tmp.replace(path)


def load_replay(model: ClippedDDPG, env: P3VecEnv, path: Path) -> None:
    """Fill the agent's buffer and the env's kept day from :func:`save_replay`'s file."""
    rb = model.buffer
    with np.load(path) as z:
        n = z["observations"].shape[0]
        for k in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
            getattr(rb, k)[:n] = z[k]
        rb.pos, rb.full = int(z["pos"]), bool(z["full"])
        if "best_obj" in z:
            env.kept_day = KeptDay(float(z["best_obj"]), z["best_obs"].copy(), z["best_act"].copy())


def read_returns(episodes_csv: Path) -> np.ndarray:
    if not episodes_csv.is_file():
        return np.zeros(0)
    with episodes_csv.open() as fh:
        rows = list(csv.DictReader(fh))
    return np.array([float(r["return"]) for r in rows])


def reference_objectives(problem: P3Problem, out: Path, time_limit_s: float = 30.0) -> dict[str, Any]:
    """The training problem's exact optimum (HiGHS, at most ``time_limit_s``; None where it finds no
    plan: infeasible or out of time) and greedy's objective (``twin.model.evaluate``); for a
    steady-state problem, exact's and greedy's own steady states.  Kept in ``out/references.json``
    (a resumed run reads them back)."""
    path = out / "references.json"
    if path.is_file():
        return json.loads(path.read_text())
    from uav_twin.policies.exact import solve_exact
    from uav_twin.policies.greedy import greedy_schedule

    if problem.end_target_wh is not None:  # a steady-state day: exact's and greedy's own steady states
        from uav_twin.policies.common.steady import steady_state_day

        res = solve_exact(problem.starting_from(None), time_limit=time_limit_s, bound=False, periodic=True)
        exact = None if res.schedule is None else res.objective
        g = steady_state_day(problem.starting_from(None), greedy_schedule, name="greedy")
        greedy = float(problem.starting_from(g.start_wh).evaluate(g.schedule).objective)
    else:
        res = solve_exact(problem, time_limit=time_limit_s, bound=False, explain=False)
        exact = None if res.schedule is None else float(problem.evaluate(res.schedule).objective)
        greedy = float(problem.evaluate(greedy_schedule(problem)).objective)
    refs: dict[str, float | None] = {"exact": exact, "greedy": greedy}
    atomic_write_text(path, json.dumps(refs) + "\n")
    return refs


def read_evals(eval_csv: Path) -> np.ndarray:
    """``eval.csv`` as rows of (episode, objective with repair, feasible, objective raw, feasible)."""
    if not eval_csv.is_file():
        return np.zeros((0, 5))
    with eval_csv.open() as fh:
        rows = list(csv.DictReader(fh))
    keys = ("episode", "objective_repair", "feasible_repair", "objective_raw", "feasible_raw")
    return np.array([[float(r[k]) for k in keys] for r in rows]).reshape(-1, 5)


def _plot_evals(ax: Any, evals: np.ndarray, refs: dict[str, float | None]) -> None:
    """The evaluations' objective (filled: feasible) against the exact optimum and greedy."""
    for col, name, style in ((1, "evaluation, repaired", "o-"), (3, "evaluation, raw actor", "s--")):
        if evals.size:
            line = ax.plot(evals[:, 0], evals[:, col], style, ms=3, lw=1, label=name)[0]
            bad = evals[:, col + 1] == 0
            ax.plot(evals[bad, 0], evals[bad, col], "x", color=line.get_color(), ms=6)
    for key, style, color in (("exact", "-", "black"), ("greedy", ":", "tab:red")):
        if refs.get(key) is not None:
            ax.axhline(refs[key], ls=style, color=color, lw=1.2, label=f"{key} {refs[key]:.0f}")
    ax.set_ylabel("objective (x: infeasible)")
    if refs.get("exact") is not None and evals.size:  # the interesting band: greedy's level and above
        lo = min(v for v in (refs.get("greedy"), refs["exact"] * 0.8) if v is not None)
        top = max(refs["exact"], float(np.nanmax(evals[:, [1, 3]])))
        ax.set_ylim(lo - 0.02 * abs(top), top + 0.02 * abs(top))
    ax.legend(loc="lower right", fontsize=7)


def plot_convergence(
    episodes_csv: Path,
    out_png: Path,
    window: int = 300,
    label: str = "",
    eval_csv: Path | None = None,
    refs: dict[str, float | None] | None = None,
) -> None:
    """Fig. 3: episode return, moving mean over ``window`` episodes, 95 % interval of that mean; with
    ``eval_csv``, a second panel of the evaluations' true objective against ``refs`` (exact, greedy)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = read_returns(episodes_csv)
    evals = read_evals(eval_csv) if eval_csv is not None else np.zeros((0, 5))
    if eval_csv is not None:
        fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
        _plot_evals(ax2, evals, refs or {})
        ax2.set_xlabel("episode")
    else:
        fig, ax = plt.subplots(figsize=(7, 3.6))
        ax.set_xlabel("episode")
    if r.size:
        w = max(1, min(window, r.size // 4 or 1))  # short runs: a shorter window, labelled
        k = np.ones(w) / w
        mean = np.convolve(r, k, mode="valid")
        sq = np.convolve(r**2, k, mode="valid")
        half = 1.96 * np.sqrt(np.maximum(sq - mean**2, 0.0)) / np.sqrt(w)
        x = np.arange(w, r.size + 1)
        ax.plot(np.arange(1, r.size + 1), r, color="0.8", lw=0.5, label="episode")
        ax.plot(x, mean, lw=1.5, label=label or f"mean over {w}")
        ax.fill_between(x, mean - half, mean + half, alpha=0.3, label="95 % interval")
    ax.set_ylabel("episode reward")
    ax.set_title("DDPG convergence (P3)")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    tmp = out_png.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(out_png)


def _truncate_csv(path: Path, n_rows: int) -> None:
    """Drop rows past ``n_rows`` data rows (written after the checkpoint we resume from)."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines(keepends=True)
    atomic_write_text(path, "".join(lines[: n_rows + 1]))


class _Trainer:
    """One training run in ``out``: the agent (fresh or resumed), its logs and the kept actor."""

    def __init__(self, problem: P3Problem, out: Path, config: DDPGConfig, run: TrainRun):
        self.problem, self.out, self.run = problem, out, run
        self.t_start = time.perf_counter()
        self.ck = out / "checkpoint"
        self.ep_csv, self.ev_csv = out / "episodes.csv", out / "eval.csv"
        c = config
        self.env = P3VecEnv(
            problem,
            c.n_envs,
            repair=c.repair,
            reward_scale=c.reward_scale,
            order=c.order,
            start="random" if c.start_battery == "random" else "fixed",
            seed=run.seed,
        )
        self.state: dict[str, Any] = {"episodes": 0, "wall_s": 0.0, "best": None}
        self.resumed = (self.ck / "model.zip").is_file() and (self.ck / "state.json").is_file()
        self.model = self._resume(config) if self.resumed else self._fresh(config)
        self.config = self.model.config
        if not self.ep_csv.is_file():
            self.ep_csv.write_text("episode,return,noise_var,wall_s\n")
        if not self.ev_csv.is_file():
            self.ev_csv.write_text(EVAL_HEADER)
        self.best: dict[str, Any] | None = self.state.get("best")
        self.wall0 = float(self.state["wall_s"])
        self.done0 = int(self.state["episodes"])

    def _resume(self, config: DDPGConfig) -> ClippedDDPG:
        self.state = json.loads((self.ck / "state.json").read_text())
        saved = self.state.get("learner")
        if saved is None:
            raise UavTwinError(
                f"{self.out}: the checkpoint there does not name its learner (an earlier version wrote "
                "it); train into another --out"
            )
        was = config_from_dict(saved, self.state.get("config") or {})
        if was != config:
            diff = [k for k, v in config.to_dict().items() if was.to_dict().get(k) != v]
            raise UavTwinError(
                f"{self.out}: the checkpoint there trained {saved} with other options "
                f"({', '.join(diff) or 'the learner'}); resume with them or train into another --out"
            )
        model = agent_class(config).load(self.ck / "model.zip", env=self.env, device="cpu")
        if (self.ck / "replay.npz").is_file():
            load_replay(model, self.env, self.ck / "replay.npz")
        _truncate_csv(self.ep_csv, self.state["episodes"])
        return model

    def _fresh(self, config: DDPGConfig) -> ClippedDDPG:
        model = agent_class(config).from_config(self.env, config, seed=self.run.seed)
        for p in (self.ep_csv, self.ev_csv, self.out / "references.json"):
            p.unlink(missing_ok=True)
        warm = WARM_STARTS.get(config.warm_start)
        if warm is not None:
            self.state["warm"] = warm(model, self.problem, self.env, seed=self.run.seed)
        return model

    def wall(self) -> float:
        return self.wall0 + time.perf_counter() - self.t_start

    def meta(self, episodes: int, wall: float, res: dict[str, Any]) -> ModelMeta:
        p = self.problem
        steady = None if p.end_target_wh is None else [float(v) for v in p.initial_wh]
        return ModelMeta(
            config=self.config, n_uavs=p.n_uavs, n_hours=p.n_hours, seed=self.run.seed,
            scenario=p.scenario.to_dict(), episodes=episodes, wall_s=wall, eval=res,
            steady_start_wh=steady,
        )  # fmt: skip

    def evaluate(self, episodes: int, wall: float, *, log: bool = True, keep_infeasible: bool = True) -> dict:
        """Evaluate the actor; log the row; keep it as the planning model where it scores best."""
        res = evaluate_actor(self.problem, self.model.actor.mu, self.config.repair, self.config.order)
        if log:
            with self.ev_csv.open("a") as fh:
                fh.write(
                    f"{episodes},{wall:.2f},{res['objective_repair']:.4f},{int(res['feasible_repair'])},"
                    f"{res['objective_raw']:.4f},{int(res['feasible_raw'])}\n"
                )
        key = "repair" if self.config.repair != "none" else "raw"
        score = res[f"objective_{key}"] if res[f"feasible_{key}"] else -np.inf
        rank = (score > -np.inf, res["feasible_raw"], score)
        kept = self.best
        better = kept is None or not (self.out / "actor.pt").is_file()
        if not better:
            better = rank > (kept["objective"] > -np.inf, kept.get("feasible_raw", False), kept["objective"])
        if better and (keep_infeasible or res[f"feasible_{key}"]):
            self.best = {"objective": float(score), "episode": episodes, **res}
            save_actor(self.out, self.model.actor.mu, self.meta(episodes, wall, res))
        return res

    def checkpoint(self, episodes_done: int) -> None:
        self.ck.mkdir(exist_ok=True)
        self.model.save(self.ck / "model.tmp.zip")
        (self.ck / "model.tmp.zip").replace(self.ck / "model.zip")
        save_replay(self.model, self.env, self.ck / "replay.npz")
        st = {
            "episodes": episodes_done,
            "wall_s": self.wall(),
            "best": self.best,
            "warm": self.state.get("warm"),
            "learner": self.config.NAME,
            "config": self.config.to_dict(),
        }
        atomic_write_text(self.ck / "state.json", json.dumps(st, indent=1) + "\n")


def _callback(tr: _Trainer, bar: Any) -> Any:
    """The SB3 callback: episode log, progress bar, evaluations, checkpoints, the stop."""
    from stable_baselines3.common.callbacks import BaseCallback

    run = tr.run
    recent: list[float] = list(read_returns(tr.ep_csv)[-100:])

    class Progress(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.done = tr.done0
            self.next_eval = (tr.done0 // run.eval_every + 1) * run.eval_every
            self.last_eval = tr.done0
            self.next_ck = (tr.done0 // run.checkpoint_every + 1) * run.checkpoint_every

        def _on_step(self) -> bool:
            rets = tr.env.last_returns
            if rets.size == 0:
                return True
            wall = tr.wall()
            noise = tr.model.action_noise
            var = float(getattr(noise, "var", 0.0)) if noise is not None else 0.0
            with tr.ep_csv.open("a") as fh:
                for r in rets:
                    self.done += 1
                    fh.write(f"{self.done},{r:.4f},{var:.5f},{wall:.2f}\n")
            recent.extend(rets.tolist())
            del recent[:-100]
            bar.update(rets.size)
            bar.set_postfix(reward=f"{np.mean(recent):.0f}", var=f"{var:.2f}", refresh=False)
            if self.done >= self.next_eval:
                self.next_eval += run.eval_every
                self.last_eval = self.done
                res = tr.evaluate(self.done, wall)
                bar.write(
                    f"episode {self.done}: objective {res['objective_repair']:.1f} (repair, "
                    f"{'feasible' if res['feasible_repair'] else 'INFEASIBLE'}), "
                    f"{res['objective_raw']:.1f} (raw, {'feasible' if res['feasible_raw'] else 'infeasible'})"
                )
            if self.done >= self.next_ck:
                self.next_ck += run.checkpoint_every
                tr.checkpoint(self.done)
            if self.done >= run.episodes:
                return False
            limit = run.time_limit_s
            return not (limit is not None and time.perf_counter() - tr.t_start > limit)

    return Progress()


def steady_training_problem(problem: P3Problem) -> P3Problem:
    """``start_battery = "steady"``: the day from the start of the rollout planner's steady state
    (greedy's steady-state start or a scaled copy, :func:`policies.common.steady.steady_day_from`)
    that must end on the ground with its sorted batteries dominating that start
    (:meth:`P3Problem.steady_from`); one line where greedy has no steady state."""
    from uav_twin.policies.planners import make_schedule

    try:
        _, info = make_schedule("rollout", problem.scenario, None, problem=problem, periodic=True)  # type: ignore[arg-type]
    except UavTwinError as err:
        raise UavTwinError(f"--start-battery steady trains from a steady state, and {err}") from None
    return problem.steady_from(info["start_wh"])


def train_actor(
    problem: P3Problem, out_dir: str | Path, config: DDPGConfig, run: TrainRun | None = None
) -> dict:
    """Train (or resume in ``out_dir``) the learner of ``config`` until ``run.episodes`` episodes
    or ``run.time_limit_s``.  ``config.n_envs`` days run in lockstep; each lockstep hour adds
    ``n_envs`` transitions and makes ``config.gradient_steps`` updates.  The saved planning model
    is the actor seen at the evaluations whose day with the training repair is feasible, then whose
    raw day (no repair) is feasible too, then with the best true objective (``twin.model.evaluate``,
    with the training repair); the model remembers the repair and plans with it."""
    import torch as th
    from tqdm import tqdm

    if config.dagger_rounds:
        raise UavTwinError(
            "--dagger-rounds refines the greedy warm start of a generalist: train --family FAMILY.toml "
            "--warm-start greedy --dagger-rounds K"
        )
    run = run or TrainRun()
    th.set_num_threads(max(1, min(2, run.threads)))
    if config.start_battery == "steady":
        problem = steady_training_problem(problem)
    if config.warm_start == "generalist":  # refused before the folder is made
        from uav_twin.policies.actor.warm import check_generalist_fits

        check_generalist_fits(problem)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tr = _Trainer(problem, out, config, run)
    try:  # TensorBoard logs too, when it is installed
        import tensorboard  # noqa: F401

        tr.model.tensorboard_log = str(out / "tb")
    except ImportError:
        pass
    bar = tqdm(
        total=run.episodes,
        initial=min(tr.done0, run.episodes),
        disable=not run.progress,
        unit="ep",
        dynamic_ncols=True,
    )
    cb = _callback(tr, bar)
    if not tr.resumed:  # the starting actor (the warm start's, if any) is evaluation 0
        res0 = tr.evaluate(0, time.perf_counter() - tr.t_start, keep_infeasible=False)
        bar.write(
            f"start: objective {res0['objective_repair']:.1f} (repair), {res0['objective_raw']:.1f} (raw)"
        )
    if tr.done0 < run.episodes:
        n_hours, n_envs = problem.n_hours, tr.config.n_envs
        steps = (run.episodes - tr.done0) * n_hours + n_envs * n_hours
        tr.model.learn(steps, callback=cb, reset_num_timesteps=not tr.resumed, progress_bar=False)
    bar.close()
    done, wall = cb.done, tr.wall()
    res = tr.evaluate(done, wall, log=done > cb.last_eval)  # the final actor is an evaluation too
    tr.checkpoint(done)
    tr.model.save(out / "model.tmp.zip")
    (out / "model.tmp.zip").replace(out / "model.zip")
    refs = reference_objectives(problem, out)
    plot_convergence(tr.ep_csv, out / "convergence.png", eval_csv=tr.ev_csv, refs=refs)
    return {"episodes": done, "wall_s": wall, "best": tr.best, "final": res, "resumed": tr.resumed}
