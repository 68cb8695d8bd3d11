"""The generalist on unseen members of its family: share of the exact optimum, raw-actor feasibility,
plan time, against greedy (and, with flags, rollout, the generalist refined by rollout and its best
of K noisy days).

    .venv/bin/python bench/bench_generalist.py [--model DIR] [--members 20] [--seed 20261220]
        [--heldout FILE] [--exact-limit 30] [--rollout] [--refine] [--samples K] [--png FILE]
        [--json FILE]

The held-out set: members drawn from the model's family with ``--seed`` (a stream apart from the
training's and its validation's), each UAV's start battery drawn too; a member is kept where the
exact planner (HiGHS, ``--exact-limit`` s) finds a plan, until ``--members`` are kept (members with
no plan at all, or none in time, are counted and reported).  The set with its exact objectives is
written to ``--heldout`` (default ``bench/generalist_heldout.json``) and read back on a re-run with
the same seed and size.  Per member: the generalist's day through its training repair ('floor'),
the raw actor's day (no repair: feasible or not), greedy's, and greedy's day through the
generalist's repair (what the repair alone is worth), each day also improved by pairwise
exchange (``+exchange``, :mod:`policies.exchange`), all by twin.model.evaluate; plan time
is the wall time of ``ddpg_schedule`` (the actor's forwards and the repair, model loading included).
The box plot (``--png``) shows each planner's share of exact with the 98 % and 99 % lines.
Timings on the shared 2-core machine are noisy.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from uav_twin.policies.actor.model import load_meta
from uav_twin.policies.actor.plan import ddpg_schedule
from uav_twin.policies.common.problem import P3Problem, make_problem
from uav_twin.policies.exact import solve_exact
from uav_twin.policies.exchange import exchange_schedule
from uav_twin.policies.family.env import FamilyDraws
from uav_twin.policies.family.spec import Family
from uav_twin.policies.greedy import greedy_schedule
from uav_twin.policies.p3.day import base_day, greedy_base
from uav_twin.policies.planners import FAMILY_DDPG_MODEL, default_mapping, model_folder
from uav_twin.twin.model.io import atomic_write_text
from uav_twin.twin.model.scenario import Scenario

HERE = Path(__file__).resolve().parent


def heldout_set(family: Family, n: int, seed: int, limit: float, path: Path) -> dict:
    """The held-out members (scenario, start batteries, exact objective), drawn or read back; the
    file is written after each member, and a run with the same seed goes on from it."""
    data = {"seed": seed, "exact_limit_s": limit, "draws": 0, "dropped": {"infeasible": 0, "time_limit": 0}}
    data["members"] = []
    if path.is_file():
        old = json.loads(path.read_text())
        if old.get("seed") == seed:
            data = old
    mapping = default_mapping(family.n_max)[0]
    draws = FamilyDraws(family, mapping, seed)
    for _ in range(data["draws"]):  # the stream up to where the file ends
        family.draw(draws.rng)
    members, dropped = data["members"], data["dropped"]
    while len(members) < n and data["draws"] < 6 * n:
        p = draws.problem()
        data["draws"] += 1
        t0 = time.perf_counter()
        res = solve_exact(p, time_limit=limit, bound=False, explain=False)
        dt = time.perf_counter() - t0
        if res.schedule is None or not p.evaluate(res.schedule).feasible:
            dropped["infeasible" if res.status == "infeasible" else "time_limit"] += 1
        else:
            members.append({
                "scenario": p.scenario.to_dict(),
                "start_wh": [float(v) for v in p.initial_wh],
                "exact": float(p.evaluate(res.schedule).objective),
                "exact_status": res.status,
                "exact_s": dt,
            })  # fmt: skip
            n_uavs, obj = p.scenario.fleet.n_uavs, members[-1]["exact"]
            print(
                f"  held-out member {len(members)}: N = {n_uavs}, exact {obj:.1f} ({res.status}, {dt:.0f} s)",
                flush=True,
            )
        atomic_write_text(path, json.dumps(data, indent=1) + "\n")
    return {**data, "members": members[:n]}


def _problem(member: dict, mapping) -> P3Problem:
    s = Scenario.from_dict(member["scenario"])
    return make_problem(s, mapping).starting_from(member["start_wh"])


def _exchanged(p: P3Problem, sched: np.ndarray, ex: float) -> float:
    """The share of exact of ``sched`` improved by pairwise exchange (NaN where it is infeasible)."""
    res = exchange_schedule(p, sched)
    return res.objective / ex if np.isfinite(res.objective) else float("nan")


def bench(args: argparse.Namespace) -> dict:
    meta = load_meta(args.model)
    if meta.family is None:
        raise SystemExit(f"{args.model}: not a generalist (its meta.json records no family)")
    family = Family.from_dict(meta.family)
    data = heldout_set(family, args.members, args.seed, args.exact_limit, Path(args.heldout))
    mapping = default_mapping(family.n_max)[0]
    rows = []
    for k, m in enumerate(data["members"]):
        p = _problem(m, mapping)
        ex = m["exact"]
        row: dict = {"member": k, "n_uavs": p.n_uavs, "exact": ex}
        t0 = time.perf_counter()
        sched, _ = ddpg_schedule(p, args.model)
        row["plan_s"] = time.perf_counter() - t0
        ev = p.evaluate(sched)
        row["generalist"] = ev.objective / ex if ev.feasible else float("nan")
        row["generalist+exchange"] = _exchanged(p, sched, ex)
        raw = p.evaluate(ddpg_schedule(p, args.model, repair="none")[0])
        row["raw_feasible"] = bool(raw.feasible)
        row["raw"] = raw.objective / ex if raw.feasible else float("nan")
        g = p.evaluate(greedy_schedule(p))
        row["greedy"] = g.objective / ex if g.feasible else float("nan")
        rep = "floor" if meta.config.repair == "none" else meta.config.repair  # the generalist's own
        gr_day = base_day(p, greedy_base(p), rep, "battery")  # what the repair alone gives greedy
        gr = p.evaluate(gr_day)
        row["greedy+repair"] = gr.objective / ex if gr.feasible else float("nan")
        row["greedy+repair+exchange"] = _exchanged(p, gr_day, ex)
        if args.samples:
            t0 = time.perf_counter()
            day_s, info_s = ddpg_schedule(p, args.model, samples=args.samples)
            row["samples_s"] = time.perf_counter() - t0
            ev_s = p.evaluate(day_s)
            row["generalist+samples"] = ev_s.objective / ex if ev_s.feasible else float("nan")
            # as plan --samples K --exchange: the kept day and the runner-up each exchanged, the best
            row["generalist+samples+exchange"] = np.nanmax(
                [_exchanged(p, d, ex) for d in (day_s, *info_s.get("alternatives", []))]
            )
        if args.refine:
            t0 = time.perf_counter()
            ev_r = p.evaluate(ddpg_schedule(p, args.model, refine=True)[0])
            row["refine_s"] = time.perf_counter() - t0
            row["generalist+refine"] = ev_r.objective / ex if ev_r.feasible else float("nan")
        if args.rollout:
            from uav_twin.policies.planners import make_schedule

            t0 = time.perf_counter()
            day_o = make_schedule("rollout", p.scenario, mapping, problem=p)[0]
            ev_o = p.evaluate(day_o)
            row["rollout_s"] = time.perf_counter() - t0
            row["rollout"] = ev_o.objective / ex if ev_o.feasible else float("nan")
            row["rollout+exchange"] = _exchanged(p, day_o, ex)
        rows.append(row)
        print(
            f"member {k:2d} N = {p.n_uavs:2d}: generalist {row['generalist']:.2%} (raw "
            f"{'feasible' if row['raw_feasible'] else 'infeasible'}), greedy {row['greedy']:.2%}, "
            f"greedy+repair {row['greedy+repair']:.2%}, +exchange: generalist "
            f"{row['generalist+exchange']:.2%}, greedy+repair {row['greedy+repair+exchange']:.2%}, plan "
            f"{row['plan_s'] * 1000:.0f} ms"
            + (
                f", +samples {row['generalist+samples']:.2%} (+exchange "
                f"{row['generalist+samples+exchange']:.2%}, {row['samples_s']:.1f} s)"
                if args.samples
                else ""
            )
            + (f", +refine {row['generalist+refine']:.2%}" if args.refine else "")
            + (f", rollout {row['rollout']:.2%} ({row['rollout_s']:.0f} s)" if args.rollout else ""),
            flush=True,
        )
    return {"model": str(args.model), "heldout": data, "rows": rows}


KEYS = (
    "greedy", "greedy+repair", "greedy+repair+exchange", "raw", "generalist", "generalist+exchange",
    "generalist+samples", "generalist+samples+exchange", "generalist+refine", "rollout", "rollout+exchange",
)  # fmt: skip


def summary(res: dict) -> dict:
    rows = res["rows"]
    out: dict = {"members": len(rows), "dropped": res["heldout"]["dropped"]}
    for key in KEYS:
        v = np.array([r[key] for r in rows if key in r], dtype=float)
        if v.size == 0:
            continue
        ok = np.isfinite(v)
        out[key] = {
            "feasible": int(ok.sum()),
            "median": float(np.nanmedian(v)) if ok.any() else None,
            "min": float(np.nanmin(v)) if ok.any() else None,
            "at_least_98": int((v[ok] >= 0.98).sum()),
            "at_least_99": int((v[ok] >= 0.99).sum()),
        }
    out["raw_feasible"] = int(sum(r["raw_feasible"] for r in rows))
    out["plan_ms_median"] = float(np.median([r["plan_s"] for r in rows]) * 1000)
    for key in ("samples_s", "rollout_s"):
        if rows and key in rows[0]:
            out[f"{key}_median"] = float(np.median([r[key] for r in rows]))
    return out


def box_plot(res: dict, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in KEYS if k in res["rows"][0]]
    data = [[100 * r[k] for r in res["rows"] if np.isfinite(r[k])] for k in keys]
    fig, ax = plt.subplots(figsize=(max(6.5, 1.0 * len(keys)), 4.2))
    ax.boxplot(data, showfliers=True)
    names = [k.replace("+", "\n+") for k in keys]
    ax.set_xticks(
        range(1, len(keys) + 1),
        [f"{k}\n({len(d)} feasible)" for k, d in zip(names, data, strict=True)],
        fontsize=8,
    )
    for y, style in ((98, "--"), (99, ":")):
        ax.axhline(y, ls=style, color="black", lw=1, label=f"{y} %")
    ax.set_ylabel("objective, % of exact")
    ax.set_title(f"{len(res['rows'])} held-out family members (feasible plans only)")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--model", default=str(FAMILY_DDPG_MODEL), help="a generalist's folder (default: the shipped one)"
    )
    ap.add_argument("--members", type=int, default=20)
    ap.add_argument("--seed", type=int, default=20261220)
    ap.add_argument("--heldout", default=str(HERE / "generalist_heldout.json"))
    ap.add_argument("--exact-limit", type=float, default=30.0)
    ap.add_argument("--rollout", action="store_true", help="also the rollout planner (seconds a member)")
    ap.add_argument("--refine", action="store_true", help="also the generalist refined by rollout")
    ap.add_argument(
        "--samples", type=int, default=0, metavar="K", help="also the generalist's best of K noisy days"
    )
    ap.add_argument("--png", default=str(HERE.parent / "docs" / "img" / "p3_generalist_box.png"))
    ap.add_argument("--json", help="write the rows and the summary here")
    args = ap.parse_args()
    args.model = str(model_folder(args.model))
    import torch as th

    th.set_num_threads(1)
    res = bench(args)
    s = summary(res)
    print(json.dumps(s, indent=1))
    box_plot(res, Path(args.png))
    print(f"wrote {args.png}")
    if args.json:
        Path(args.json).write_text(json.dumps({**res, "summary": s}, indent=1) + "\n")


if __name__ == "__main__":
    main()
