"""Training the Table II DDPG on P3: progress bar, periodic true-objective evaluation, CSV logs,
resumable checkpoints, the model folder and ``convergence.png`` (paper Fig. 3).

Output folder::

    episodes.csv     episode, return (unscaled reward), noise variance, wall s
    eval.csv         episode, objective (twin.evaluate) with and without repair, feasible flags
    checkpoint/      model.zip (SB3 agent incl. optimiser and noise state), replay.npz, state.json
    actor.pt, meta.json   the planning model (best evaluated actor), see policies.ddpg.policy
    model.zip        the last SB3 agent
    convergence.png  episode return, moving mean over 300 episodes with its 95 % interval
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.ddpg.agent import TABLE_II, ClippedDDPG, P3VecEnv, level_to_action, make_agent
from uav_twin.policies.ddpg.policy import rollout, save_actor, torch_act_fn
from uav_twin.policies.greedy import greedy_levels
from uav_twin.policies.p3.env import P3Batch, repair_mode
from uav_twin.twin.io import atomic_write_text


def _eval(problem: P3Problem, mu: Any, repair: bool | str = True, order: str = "index") -> dict[str, Any]:
    """Objective of the deterministic actor with the training repair mode ('repair') and without ('raw')."""
    was = mu.training
    mu.eval()
    act = torch_act_fn(mu)
    out: dict[str, Any] = {}
    mode = repair_mode(repair) if repair_mode(repair) != "none" else "floor"
    for tag, rep in (("repair", mode), ("raw", False)):
        ev = problem.evaluate(rollout(problem, act, repair=rep, order=order))
        out[f"objective_{tag}"] = float(ev.objective)
        out[f"feasible_{tag}"] = bool(ev.feasible)
    mu.train(was)
    return out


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
    """Warm start from the greedy baseline (stated; not in the paper).

    1. Demonstrations: ``episodes`` episodes of the greedy policy with each UAV's level
       replaced by a random one with probability ``eps``; their transitions (applied actions)
       go into the replay buffer.
    2. Behaviour cloning: the actor regresses the greedy level centres on the visited states
       (MSE, Adam 1e-3, batches of 512); the target actor is copied from it.
    3. Policy evaluation: ``critic_steps`` Table II critic updates with the actor frozen.
    Then ordinary DDPG (Table II noise from its start value) takes over.
    """
    import torch as th
    from stable_baselines3.common.logger import Logger

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed + 12345)
    n = env.num_envs
    batch = P3Batch(problem, n, repair=env.batch.repair_mode, order=env.batch.order)
    X, Y = [], []
    rb = model.replay_buffer
    chosen = getattr(model, "store_action", None) == "chosen"
    for _ in range(max(1, episodes // n)):
        obs = batch.reset()
        for t in range(problem.n_hours):
            lv = np.take_along_axis(greedy_levels(problem, t, batch.prev, batch.e), batch.slots(), axis=1)
            noisy = np.where(rng.random(lv.shape) < eps, rng.integers(0, 3, lv.shape), lv)
            nxt, r, done, comps = batch.step(level_to_action(noisy))
            X.append(obs)
            Y.append(level_to_action(lv))
            infos = [{} for _ in range(n)]
            stored = level_to_action(noisy if chosen else comps["agent_levels"])
            rb.add(obs, nxt, stored, (r * env.reward_scale).astype(np.float32),
                   np.full(n, bool(done)), infos)  # fmt: skip
            obs = nxt
    Xa = th.as_tensor(np.concatenate(X))
    Ya = th.as_tensor(np.concatenate(Y))
    mu = model.actor.mu
    opt = th.optim.Adam(mu.parameters(), lr=1e-3)
    g = th.Generator().manual_seed(seed)
    loss = th.tensor(0.0)
    for _ in range(bc_steps):
        idx = th.randint(0, Xa.shape[0], (512,), generator=g)
        loss = th.nn.functional.mse_loss(mu(Xa[idx]), Ya[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.actor_target.load_state_dict(model.actor.state_dict())
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.actor_frozen = True
    model.train(gradient_steps=critic_steps, batch_size=model.batch_size)
    model.actor_frozen = False
    return {
        "demo_transitions": float(Xa.shape[0] * 1.0),
        "bc_loss": float(loss.item()),
        "warm_s": time.perf_counter() - t0,
    }


def _save_replay(model: ClippedDDPG, path: Path) -> None:
    rb = model.replay_buffer
    n = rb.buffer_size if rb.full else rb.pos
    arrays = {
        k: getattr(rb, k)[:n] for k in ("observations", "next_observations", "actions", "rewards", "dones")
    }
    arrays["timeouts"] = rb.timeouts[:n]
    best = getattr(model.env, "best_day", None)  # self-imitation's kept day (sil_weight)
    if best is not None:
        arrays.update(best_obj=np.array(best[0]), best_obs=best[1], best_act=best[2])
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, pos=np.array(rb.pos), full=np.array(rb.full), **arrays)
    tmp.replace(path)


def _load_replay(model: ClippedDDPG, path: Path) -> None:
    rb = model.replay_buffer
    with np.load(path) as z:
        n = z["observations"].shape[0]
        for k in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
            getattr(rb, k)[:n] = z[k]
        rb.pos, rb.full = int(z["pos"]), bool(z["full"])
        if "best_obj" in z and model.env is not None:
            model.env.best_day = (float(z["best_obj"]), z["best_obs"].copy(), z["best_act"].copy())  # type: ignore[attr-defined]


def plot_convergence(episodes_csv: Path, out_png: Path, window: int = 300, label: str = "") -> None:
    """Fig. 3: episode return, moving mean over ``window`` episodes, 95 % interval of that mean."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = _read_returns(episodes_csv)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    if r.size:
        w = max(1, min(window, r.size // 4 or 1))  # short runs: a shorter window, labelled
        k = np.ones(w) / w
        mean = np.convolve(r, k, mode="valid")
        sq = np.convolve(r**2, k, mode="valid")
        std = np.sqrt(np.maximum(sq - mean**2, 0.0))
        half = 1.96 * std / np.sqrt(w)
        x = np.arange(w, r.size + 1)
        ax.plot(np.arange(1, r.size + 1), r, color="0.8", lw=0.5, label="episode")
        ax.plot(x, mean, lw=1.5, label=label or f"mean over {w}")
        ax.fill_between(x, mean - half, mean + half, alpha=0.3, label="95 % interval")
    ax.set_xlabel("episode")
    ax.set_ylabel("episode reward")
    ax.set_title("DDPG convergence (P3)")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    tmp = out_png.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(out_png)


def _read_returns(episodes_csv: Path) -> np.ndarray:
    if not episodes_csv.is_file():
        return np.zeros(0)
    with episodes_csv.open() as fh:
        rows = list(csv.DictReader(fh))
    return np.array([float(r["return"]) for r in rows])


def train_ddpg(
    problem: P3Problem,
    out_dir: str | Path,
    *,
    episodes: int = 5000,
    seed: int = 0,
    n_envs: int = 16,
    gradient_steps: int = 4,
    repair: bool | str = True,
    reward_scale: float = 0.01,
    learning_starts_episodes: int = 50,
    eval_every: int = 200,
    checkpoint_every: int = 1000,
    time_limit_s: float | None = None,
    progress: bool = True,
    hp: dict[str, Any] | None = None,
    threads: int = 1,
    warm_start: str | None = None,
    order: str = "index",
) -> dict[str, Any]:
    """Train (or resume in ``out_dir``) until ``episodes`` episodes or ``time_limit_s``.

    ``warm_start="greedy"``: :func:`warm_start_greedy` before training (stated trick).
    ``repair``: False/'none' (the paper), True/'floor' (feasibility repair) or 'promote' (also
    serve beyond the floor where the marginal users beat C x the energy; see
    :func:`policies.p3.env.repair_levels`); the model remembers it and plans with it.
    ``n_envs`` episodes run in lockstep; each vector step adds ``n_envs`` transitions and makes
    ``gradient_steps`` Table II updates.  The saved planning model is the actor with the best
    true objective (``twin.evaluate``, with repair when ``repair``) seen at the evaluations.
    """
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    th.set_num_threads(max(1, min(2, int(threads))))
    repair = repair_mode(repair)
    if repair == "floor":
        repair_meta: bool | str = True  # as models written before the modes existed
    else:
        repair_meta = False if repair == "none" else repair
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    ck = out / "checkpoint"
    env = P3VecEnv(problem, n_envs, repair=repair, reward_scale=reward_scale, order=order)
    repair_on = repair != "none"
    ep_csv, ev_csv = out / "episodes.csv", out / "eval.csv"
    state: dict[str, Any] = {"episodes": 0, "wall_s": 0.0, "best": None}
    if (ck / "model.zip").is_file() and (ck / "state.json").is_file():
        state = json.loads((ck / "state.json").read_text())
        model = ClippedDDPG.load(ck / "model.zip", env=env, device="cpu")
        if (ck / "replay.npz").is_file():
            _load_replay(model, ck / "replay.npz")
        _truncate_csv(ep_csv, state["episodes"])
        resumed = True
    else:
        model = make_agent(
            env,
            seed=seed,
            gradient_steps=gradient_steps,
            learning_starts=0 if warm_start else learning_starts_episodes * problem.n_hours,
            hp=hp,
        )
        for p in (ep_csv, ev_csv):
            p.unlink(missing_ok=True)
        resumed = False
        if warm_start == "greedy":
            state["warm"] = warm_start_greedy(model, problem, env, seed=seed)
        elif warm_start not in (None, "none"):
            raise ValueError(f"warm_start must be None or 'greedy', got {warm_start!r}")
    try:  # TensorBoard logs too, when it is installed
        import tensorboard  # noqa: F401

        model.tensorboard_log = str(out / "tb")
    except ImportError:
        pass
    if not ep_csv.is_file():
        ep_csv.write_text("episode,return,noise_var,wall_s\n")
    if not ev_csv.is_file():
        ev_csv.write_text("episode,wall_s,objective_repair,feasible_repair,objective_raw,feasible_raw\n")

    best = state.get("best")
    wall0 = float(state["wall_s"])
    done0 = int(state["episodes"])
    h = {**TABLE_II, **(hp or {})}

    def meta(extra: dict[str, Any]) -> dict[str, Any]:
        return {
            "n_uavs": problem.n_uavs,
            "n_hours": problem.n_hours,
            "obs_dim": 2 * problem.n_uavs + 1,
            "net_arch": list(h["net_arch"]),
            "repair": repair_meta,
            "order": order,
            "reward_scale": reward_scale,
            "n_envs": n_envs,
            "gradient_steps": gradient_steps,
            "seed": seed,
            "warm_start": warm_start,
            "table_ii": h,
            "scenario": problem.scenario.to_dict(),
            **extra,
        }

    def checkpoint(episodes_done: int) -> None:
        ck.mkdir(exist_ok=True)
        model.save(ck / "model.tmp.zip")
        (ck / "model.tmp.zip").replace(ck / "model.zip")
        _save_replay(model, ck / "replay.npz")
        st = {
            "episodes": episodes_done,
            "wall_s": wall0 + time.perf_counter() - t_start,
            "best": best,
            "warm": state.get("warm"),
        }
        atomic_write_text(ck / "state.json", json.dumps(st, indent=1) + "\n")

    bar = tqdm(
        total=episodes, initial=min(done0, episodes), disable=not progress, unit="ep", dynamic_ncols=True
    )
    recent: list[float] = list(_read_returns(ep_csv)[-100:])

    class CB(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.done = done0
            self.next_eval = (done0 // eval_every + 1) * eval_every
            self.last_eval = done0
            self.next_ck = (done0 // checkpoint_every + 1) * checkpoint_every

        def _on_step(self) -> bool:
            nonlocal best
            rets = env.last_returns
            if rets.size == 0:
                return True
            wall = wall0 + time.perf_counter() - t_start
            var = model.action_noise.var if model.action_noise is not None else 0.0
            with ep_csv.open("a") as fh:
                for r in rets:
                    self.done += 1
                    fh.write(f"{self.done},{r:.4f},{var:.5f},{wall:.2f}\n")
            recent.extend(rets.tolist())
            del recent[:-100]
            bar.update(rets.size)
            bar.set_postfix(reward=f"{np.mean(recent):.0f}", var=f"{var:.2f}", refresh=False)
            if self.done >= self.next_eval:
                self.next_eval += eval_every
                self.last_eval = self.done
                res = _eval(problem, model.actor.mu, repair, order)
                with ev_csv.open("a") as fh:
                    fh.write(
                        f"{self.done},{wall:.2f},{res['objective_repair']:.4f},{int(res['feasible_repair'])},"
                        f"{res['objective_raw']:.4f},{int(res['feasible_raw'])}\n"
                    )
                key = "repair" if repair_on else "raw"
                score = res[f"objective_{key}"] if res[f"feasible_{key}"] else -np.inf
                if best is None or score > best["objective"]:
                    best = {"objective": float(score), "episode": self.done, **res}
                    save_actor(
                        out, model.actor.mu, meta({"episodes": self.done, "wall_s": wall, "eval": res})
                    )
                bar.write(
                    f"episode {self.done}: objective {res['objective_repair']:.1f} (repair, "
                    f"{'feasible' if res['feasible_repair'] else 'INFEASIBLE'}), "
                    f"{res['objective_raw']:.1f} (raw, {'feasible' if res['feasible_raw'] else 'infeasible'})"
                )
            if self.done >= self.next_ck:
                self.next_ck += checkpoint_every
                checkpoint(self.done)
            if self.done >= episodes:
                return False
            return not (time_limit_s is not None and time.perf_counter() - t_start > time_limit_s)

    cb = CB()
    if not resumed:  # the starting actor (the warm start's, if any) is evaluation 0
        res0 = _eval(problem, model.actor.mu, repair, order)
        with ev_csv.open("a") as fh:
            fh.write(
                f"0,{time.perf_counter() - t_start:.2f},{res0['objective_repair']:.4f},"
                f"{int(res0['feasible_repair'])},{res0['objective_raw']:.4f},{int(res0['feasible_raw'])}\n"
            )
        key0 = "repair" if repair_on else "raw"
        if res0[f"feasible_{key0}"]:
            best = {"objective": res0[f"objective_{key0}"], "episode": 0, **res0}
            save_actor(
                out,
                model.actor.mu,
                meta({"episodes": 0, "wall_s": time.perf_counter() - t_start, "eval": res0}),
            )
        bar.write(
            f"start: objective {res0['objective_repair']:.1f} (repair), {res0['objective_raw']:.1f} (raw)"
        )
    if done0 < episodes:
        remaining_steps = (episodes - done0) * problem.n_hours + n_envs * problem.n_hours
        model.learn(remaining_steps, callback=cb, reset_num_timesteps=not resumed, progress_bar=False)
    bar.close()
    done = cb.done
    wall = wall0 + time.perf_counter() - t_start
    res = _eval(problem, model.actor.mu, repair, order)
    if done > cb.last_eval:  # the final actor is an evaluation too
        with ev_csv.open("a") as fh:
            fh.write(
                f"{done},{wall:.2f},{res['objective_repair']:.4f},{int(res['feasible_repair'])},"
                f"{res['objective_raw']:.4f},{int(res['feasible_raw'])}\n"
            )
    key = "repair" if repair_on else "raw"
    score = res[f"objective_{key}"] if res[f"feasible_{key}"] else -np.inf
    if best is None or score > best["objective"] or not (out / "actor.pt").is_file():
        best = {"objective": float(score), "episode": done, **res}
        save_actor(out, model.actor.mu, meta({"episodes": done, "wall_s": wall, "eval": res}))
    checkpoint(done)
    model.save(out / "model.tmp.zip")
    (out / "model.tmp.zip").replace(out / "model.zip")
    plot_convergence(ep_csv, out / "convergence.png")
    return {"episodes": done, "wall_s": wall, "best": best, "final": res, "resumed": resumed}


def _truncate_csv(path: Path, n_rows: int) -> None:
    """Drop rows past ``n_rows`` data rows (written after the checkpoint we resume from)."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines(keepends=True)
    atomic_write_text(path, "".join(lines[: n_rows + 1]))
