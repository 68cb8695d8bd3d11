"""P3 benchmark: planner quality against the exact optimum, training cost, env throughput, exact timing.

    .venv/bin/python bench/bench_p3.py [--ddpg-minutes 4] [--models DIR] [--reuse] [--skip-ddpg]
        [--quick] [--only N,C,drag;...] [--seed S] [--eval-every E] [--json FILE]
        [--preset {table-ii,model-pi}] [learner flags, as 'uav-twin train': --sil-weight W, ...]

(1) env throughput: environment transitions per second (all N UAVs of one env for one hour),
    batched in numpy, without the repair layer and with each repair mode;
(2) exact planner: time to optimality and the proven gap (2 Wh bins; bound from the ``ceil``
    relaxation) at N = 16 and 17, limit 120 s; and on the default scenario with N = 15 the
    infeasibility proof with the hours whose service floors cannot all be met;
(3) quality: for N = 16, 17 (full drag) and N = 15 (airframe.profile_drag = false) and
    C in {0.05, 0.1, 0.5}: objective of ddpg and greedy as a fraction of the exact plan's and
    of its bound, violations (C3.1 / C3.2 / empty battery) of each, all by twin.model.evaluate;
    also the greedy plan passed through the 'promote' repair ("greedy+promote"), which shows
    what that repair alone is worth; the fortified-rollout planner from greedy ("rollout",
    policies.rollout, no learning); and each DDPG run's actor improved by the same rollout with
    the actor as its base policy ("ddpg+rollout", ``uav-twin plan --policy ddpg --refine``);
(4) training cost: wall time and episodes of each DDPG run, and the first evaluated episode
    whose (repaired) plan reached 97 % of the exact objective; and the critic's calibration along the
    greedy day (policies.actor.diagnose: Q against the true return, and the sign of the advantage of
    one extra server, the move by which the optimum beats greedy).
The learner is ``--preset``'s (default table-ii, the paper's DDPG) with the learner flags given
(one per option of policies.actor.learners, as for ``uav-twin train``); DDPG plans with the
repair it was trained with.  DDPG models are trained here (``--ddpg-minutes`` each, in
``--models``; an existing model folder is reused, a checkpoint resumed).  The mapping is the
shipped P2 default (synthetic if absent).
Timings on the shared 2-core machine are noisy: compare within one run.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np

from uav_twin.policies.actor.learners import PRESETS, add_config_flags
from uav_twin.policies.common.problem import make_problem
from uav_twin.policies.exact import solve_exact
from uav_twin.policies.greedy import greedy_schedule
from uav_twin.policies.p3 import P3Batch
from uav_twin.policies.p3.day import base_day, greedy_base
from uav_twin.policies.planners import default_mapping, make_schedule
from uav_twin.twin.model.scenario import Scenario

CONFIGS = [(16, True), (17, True), (15, False)]
CS = [0.05, 0.1, 0.5]


def throughput(problem, quick: bool) -> None:
    print(f"== (1) env throughput (transitions/s, N = {problem.n_uavs})")
    rng = np.random.default_rng(0)
    for B in (1, 256, 4096) if not quick else (1, 1024):
        for rep in ("none", "floor", "promote", "promote-rollout"):
            env = P3Batch(problem, B, repair=rep)
            acts = rng.uniform(-1, 1, size=(problem.n_hours, B, problem.n_uavs))
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < (0.5 if quick else 2.0):
                env.reset()
                for t in range(problem.n_hours):
                    env.step(acts[t])
                n += B * problem.n_hours
            rate = n / (time.perf_counter() - t0)
            print(f"  batch {B:5d}  repair {rep:7}  {rate:12,.0f} steps/s")


def exact_timing(mapping, time_limit: float) -> None:
    print(f"== (2) exact planner (2 Wh bins, limit {time_limit:.0f} s, 1 thread)")
    for n in (16, 17):
        p = make_problem(Scenario().override(**{"fleet.n_uavs": n}), mapping)
        r = solve_exact(p, bin_wh=2.0, time_limit=time_limit)
        print(
            f"  N = {n}: {r.status}, objective {r.objective:.2f}, bound {r.bound:.2f}, gap {r.gap:.3%}, "
            f"{r.time_s:.1f} s (floor model + bound), {r.n_arcs} arcs"
        )
    p = make_problem(Scenario().override(**{"fleet.n_uavs": 15}), mapping)
    r = solve_exact(p, bin_wh=2.0, time_limit=time_limit)
    print(f"  N = 15 (full drag): {r.status} in {r.time_s:.1f} s; {r.message}")


def _train(problem, folder: Path, minutes: float, args) -> dict:
    from uav_twin.policies.actor.learners import config_from_flags
    from uav_twin.policies.actor.run import TrainRun
    from uav_twin.policies.actor.train import train_actor

    run = TrainRun(
        episodes=10**6,
        seed=args.seed,
        time_limit_s=minutes * 60.0,
        eval_every=args.eval_every,
        checkpoint_every=1000,
        progress=False,
    )
    return train_actor(problem, folder, config_from_flags(args.preset, args), run)


def _first_reach(folder: Path, target: float) -> tuple[int | None, float | None]:
    p = folder / "eval.csv"
    if not p.is_file():
        return None, None
    with p.open() as fh:
        for row in csv.DictReader(fh):
            if int(row["feasible_repair"]) and float(row["objective_repair"]) >= target:
                return int(row["episode"]), float(row["wall_s"])
    return None, None


def quality(mapping, args) -> list[dict]:
    print("== (3) quality vs exact (twin.model.evaluate); (4) DDPG training cost")
    rows = []
    for n, drag in CONFIGS:
        for c in CS:
            if args.only and (n, c, drag) not in args.only:
                continue
            s = Scenario().override(
                **{
                    "fleet.n_uavs": n,
                    "airframe.profile_drag": drag,
                    "service.c_energy": c,
                    "reward.energy_weight": 1.0,
                }
            )
            p = make_problem(s, mapping)
            ex = solve_exact(p, bin_wh=2.0, time_limit=args.time_limit)
            row = {"N": n, "drag": drag, "C": c, "exact": ex.objective, "bound": ex.bound, "gap": ex.gap}
            ev = p.evaluate(greedy_schedule(p))
            row["greedy"] = ev.objective
            row["greedy_viol"] = (len(ev.c31_violations), len(ev.c32_violations), len(ev.empty_battery))
            evp = p.evaluate(_greedy_promote(p))
            row["greedy_promote"] = evp.objective if evp.feasible else None
            _, ri = make_schedule("rollout", s, mapping, problem=p)
            row["rollout"] = ri["objective"] if ri["feasible"] else None
            row["rollout_s"] = ri["plan_time_s"]
            row["rollout_viol"] = (int(ri["c31_violations"]), int(ri["c32_violations"]))
            if not args.skip_ddpg:
                row.update(_ddpg_columns(p, f"N{n}_C{c}_{'drag' if drag else 'nodrag'}", ex.objective, args))
            rows.append(row)
            _print_row(row)
    return rows


def _ddpg_columns(p, name: str, exact: float, args) -> dict:
    """Train (or reuse) the case's models; the best one's plan with and without its repair, its
    training cost, its critic's calibration, and each model's day refined by rollout."""
    from uav_twin.policies.actor.model import load_meta
    from uav_twin.policies.actor.plan import ddpg_schedule

    row: dict = {}
    folders = [Path(m) / name for m in args.models.split(",")]
    t0 = time.perf_counter()
    if len(folders) == 1 and not (args.reuse and (folders[0] / "actor.pt").is_file()):
        _train(p, folders[0], args.ddpg_minutes, args)
    folder, scores = _best_model(p, folders)
    row["seed_objectives"] = scores
    meta = load_meta(folder)
    for rep in (None, False):  # None: the model's training repair mode
        sched, _ = ddpg_schedule(p, folder, repair=rep)
        e2 = p.evaluate(sched)
        tag = "ddpg" if rep is None else "ddpg_raw"
        row[tag] = e2.objective if e2.feasible else None
        row[tag + "_obj"] = e2.objective
        row[tag + "_viol"] = (
            len(e2.c31_violations),
            len(e2.c32_violations),
            len(e2.empty_battery),
        )
    st = (
        json.loads((folder / "checkpoint" / "state.json").read_text())
        if (folder / "checkpoint" / "state.json").is_file()
        else {}
    )
    row["ddpg_repair_mode"] = meta.config.repair
    row["train_episodes"] = st.get("episodes", meta.episodes)
    row["train_wall_s"] = st.get("wall_s", meta.wall_s)
    row["best_episode"] = meta.episodes
    row["reach97_episode"], row["reach97_wall_s"] = _first_reach(folder, 0.97 * exact)
    row["bench_wall_s"] = time.perf_counter() - t0
    row["critic"] = _calibration(p, folder, meta)
    refined = []  # decision-time rollout with each run's actor as the base policy
    for f in folders:
        t1 = time.perf_counter()
        sched, _ = ddpg_schedule(p, f, refine=True)
        e3 = p.evaluate(sched)
        refined.append((e3.objective if e3.feasible else None, time.perf_counter() - t1))
    row["ddpg_refine_runs"] = [v for v, _ in refined]
    row["ddpg_refine"] = max((v for v, _ in refined if v is not None), default=None)
    row["ddpg_refine_s"] = max(dt for _, dt in refined)
    return row


def _best_model(p, folders: list[Path]) -> tuple[Path, list[float | None]]:
    """Of models trained apart (e.g. one seed per core), the one whose plan scores best
    (feasible first); with the objective of each (None: infeasible)."""
    from uav_twin.policies.actor.plan import ddpg_schedule

    scores: list[float | None] = []
    for f in folders:
        if not (f / "actor.pt").is_file():
            raise SystemExit(f"{f}: no trained model (train it first, one --models folder per run)")
        ev = p.evaluate(ddpg_schedule(p, f)[0])
        scores.append(ev.objective if ev.feasible else None)
    ok = [i for i, v in enumerate(scores) if v is not None] or [0]
    return folders[max(ok, key=lambda i: scores[i] or 0.0)], scores


def _calibration(p, folder: Path, meta) -> dict | None:
    """The critic's Q against the true return along the greedy day (policies.actor.diagnose)."""
    from uav_twin.policies.actor.diagnose import critic_calibration, summarise
    from uav_twin.policies.actor.learners import agent_class

    zp = folder / "model.zip"
    if not zp.is_file():
        return None
    rep = "floor" if meta.config.repair == "none" else meta.config.repair
    model = agent_class(meta.config).load(zp, device="cpu")
    rows = critic_calibration(p, model, repair=rep, order=meta.config.order)
    return summarise(rows)


def _greedy_promote(p):
    """The greedy plan passed through the 'promote' repair (what that repair alone is worth)."""
    return base_day(p, greedy_base(p), "promote", "index")


def _parse_only(text: str) -> set:
    out = set()
    for item in text.split(";"):
        n, c, d = item.split(",")
        out.add((int(n), float(c), d.strip() == "drag"))
    return out


def _pct(v, ref) -> str:
    return "   -   " if v is None or ref is None else f"{v / ref:7.2%}"


def _print_row(r: dict) -> None:
    line = (
        f"  N={r['N']:2d} {'drag  ' if r['drag'] else 'nodrag'} C={r['C']:<4}: exact {r['exact']:8.1f} "
        f"(bound {r['bound']:8.1f}, gap {r['gap']:.2%})  greedy {_pct(r['greedy'], r['exact'])} of exact "
        f"{_pct(r['greedy'], r['bound'])} of bound, viol {r['greedy_viol']}; "
        f"greedy+promote {_pct(r['greedy_promote'], r['exact'])}; "
        f"rollout {_pct(r['rollout'], r['exact'])} ({r['rollout_s']:.1f} s, viol {r['rollout_viol']})"
    )
    if "ddpg" in r:
        ex, bd = r["exact"], r["bound"]
        line += (
            f"\n        ddpg(repair={r['ddpg_repair_mode']}) {_pct(r['ddpg'], ex)} of exact, "
            f"{_pct(r['ddpg'], bd)} of bound, "
            f"viol {r['ddpg_viol']}; ddpg(raw) {_pct(r['ddpg_raw_obj'], ex)} viol {r['ddpg_raw_viol']}; "
            f"trained {r['train_episodes']} episodes in {r['train_wall_s']:.0f} s "
            f"(best at {r['best_episode']}), 97 % reached at episode {r['reach97_episode']} "
            f"({r['reach97_wall_s']} s)"
        )
        if len(r.get("seed_objectives") or []) > 1:
            line += "; per run: " + ", ".join(_pct(v, ex) for v in r["seed_objectives"])
        line += (
            f"\n        ddpg+rollout (the actor as base) {_pct(r['ddpg_refine'], ex)} of exact "
            f"({r['ddpg_refine_s']:.1f} s); per run: " + ", ".join(_pct(v, ex) for v in r["ddpg_refine_runs"])
        )
        if r.get("critic"):
            c = r["critic"]
            line += (
                f"\n        critic on the greedy day: |Q - V| / |V| {c['q_rel_err']:.1%}, extra-server "
                f"advantage sign right in {c['adv_sign_ok']:.0%} of hours, |error| {c['adv_abs_err']:.2f} "
                f"vs |advantage| {c['true_adv_mean']:.2f} (scaled reward)"
            )
    print(line, flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description="P3 benchmark")
    ap.add_argument("--quick", action="store_true", help="short throughput runs, no exact timing section")
    ap.add_argument("--skip-ddpg", action="store_true")
    ap.add_argument("--ddpg-minutes", type=float, default=4.0, help="training budget per configuration")
    ap.add_argument(
        "--models",
        default="runs/bench_p3_models",
        help="model folder; several, comma-separated (trained apart): evaluate them and keep the best",
    )
    ap.add_argument("--reuse", action="store_true", help="reuse finished models in --models without training")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=120.0, help="exact planner's limit, s")
    ap.add_argument(
        "--only",
        type=_parse_only,
        help="quality section only for these cases, e.g. '17,0.1,drag;15,0.5,nodrag'",
    )
    ap.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default="table-ii",
        help="the learner's preset; the learner flags given override it (policies.actor.learners)",
    )
    add_config_flags(ap.add_argument_group("learner options (default: the preset's value)"))
    ap.add_argument("--eval-every", type=int, default=200, help="episodes between evaluations")
    ap.add_argument("--json", help="also write the quality rows as JSON here")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    mapping, source = default_mapping(17)
    import hashlib

    digest = hashlib.sha256(json.dumps(mapping.to_dict(), sort_keys=True).encode()).hexdigest()[:12]
    mins = make_problem(Scenario(), mapping).min_serving.tolist()
    print(f"mapping: {source}, sha256 {digest}, min serving {mins}")
    throughput(make_problem(Scenario(), mapping), args.quick)
    if not args.quick:
        exact_timing(mapping, args.time_limit)
    rows = quality(mapping, args)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
