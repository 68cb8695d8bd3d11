"""Trained for one scenario: ``train --preset model-pi`` for a fixed wall time on each held-out member
of the generalist's family, the share of exact of its day through the repair and of the raw actor.

    .venv/bin/python bench/bench_per_scenario.py [--members 0-19] [--limit 600] [--parallel 2]
        [--warm-start none|rollout|generalist|best] [--heldout FILE] [--out DIR] [--json FILE]
        [--png FILE --compare GENERALIST_JSON [--also PER_SCENARIO_JSON ...]]

The members are those of ``bench/bench_generalist.py`` (``--heldout``, default
``bench/generalist_heldout.json``: scenario, each UAV's start battery, exact's objective).  Each
training is a Ray task embedded on this machine (one CPU and one torch thread each, ``--parallel``
at once: two on the 2-core machine, so each training has one core, as in the figures of
docs/p3.md); its model goes to ``OUT/member-K``.  Rows are written to ``--json`` (default
``OUT/per_scenario.json``) as each training ends, and a re-run skips the members already there.
Per member: the kept actor's day through its training repair and raw (no repair), both by
twin.model.evaluate, as shares of exact; greedy's share beside them; with a warm start from one
day (``rollout``, ``generalist``: the shipped generalist's day, which the training fine-tunes,
``best``: the better of the two), that day's share (after the warm start's pairwise exchange);
episodes and wall time.  ``--png`` draws the held-out shares as a box plot with the 98 % and 99 %
lines: the planners of a ``bench_generalist.py --json`` file (``--compare``: greedy,
the generalist, rollout where it was run) beside this run's trainings and those of other runs of
this bench (``--also``), each labelled by its warm start.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent


def _one_member(member: dict, k: int, out: str, limit: float, warm: str) -> dict:
    """A Ray task: train model-pi on held-out member ``k`` for ``limit`` wall s and score it."""
    import sys
    from dataclasses import replace

    sys.path.insert(0, str(HERE))
    from bench_generalist import _problem

    from uav_twin.policies.actor.learners import PRESETS
    from uav_twin.policies.actor.plan import ddpg_schedule
    from uav_twin.policies.actor.run import TrainRun
    from uav_twin.policies.actor.train import train_actor
    from uav_twin.policies.greedy import greedy_schedule
    from uav_twin.policies.planners import default_mapping

    p = _problem(member, default_mapping(24)[0])
    cfg = replace(PRESETS["model-pi"], warm_start=warm)
    run = TrainRun(episodes=10**6, time_limit_s=limit, threads=1, progress=False, eval_every=64)
    res = train_actor(p, out, cfg, run)
    ex = member["exact"]
    ev = p.evaluate(ddpg_schedule(p, out)[0])
    raw = p.evaluate(ddpg_schedule(p, out, repair="none")[0])
    g = p.evaluate(greedy_schedule(p))
    share = lambda e: e.objective / ex if e.feasible else None  # noqa: E731
    warm = json.loads((Path(out) / "checkpoint" / "state.json").read_text()).get("warm") or {}
    start = warm.get(f"{warm_name}_objective") if (warm_name := warm_source(warm)) else None
    return {
        "member": k, "n_uavs": p.n_uavs, "exact": ex, "share": share(ev), "raw_share": share(raw),
        "raw_feasible": bool(raw.feasible), "greedy": share(g), "episodes": res["episodes"],
        "kept_episode": (res["best"] or {}).get("episode"), "wall_s": res["wall_s"],
        "warm_share": None if start is None or not np.isfinite(start) else start / ex,
    }  # fmt: skip


def warm_source(warm: dict) -> str | None:
    """The planner whose day a warm start cloned ('best', 'rollout', 'generalist'), from its record."""
    return next((k for k in ("best", "rollout", "generalist") if f"{k}_objective" in warm), None)


def _members(spec: str, n: int) -> list[int]:
    a, _, b = spec.partition("-")
    ks = list(range(int(a), int(b) + 1)) if b else [int(x) for x in spec.split(",")]
    bad = [k for k in ks if not 0 <= k < n]
    if bad:
        raise SystemExit(f"--members: {bad} outside the held-out set's 0..{n - 1}")
    return ks


def _gain(row: dict) -> float | None:
    """What the training added to its warm start's day (share points), where both are feasible."""
    if row.get("warm_share") is None or row["share"] is None:
        return None
    return row["share"] - row["warm_share"]


def summary(rows: list[dict]) -> dict:
    sh = np.array([r["share"] if r["share"] is not None else np.nan for r in rows], dtype=float)
    ok = np.isfinite(sh)
    return {
        "members": len(rows),
        "feasible": int(ok.sum()),
        "raw_feasible": int(sum(r["raw_feasible"] for r in rows)),
        "median": float(np.nanmedian(sh)) if ok.any() else None,
        "min": float(np.nanmin(sh)) if ok.any() else None,
        "at_least_98": int((sh[ok] >= 0.98).sum()),
        "at_least_99": int((sh[ok] >= 0.99).sum()),
        "above_warm_start": int(sum(1 for r in rows if _gain(r) is not None and _gain(r) > 1e-9)),
        "at_least_99_raw": int(sum(1 for r in rows if r["raw_share"] is not None and r["raw_share"] >= 0.99)),
    }


LABELS = {
    "none": "model-pi", "rollout": "rollout +\nmodel-pi", "generalist": "generalist\nfine-tuned",
    "best": "best day +\nmodel-pi",
}  # fmt: skip


def box_plot(compare: Path, runs: list[Path], png: Path) -> None:
    """Shares of exact (feasible plans only) of the generalist bench's planners and of each
    per-scenario run, one box each, with the 98 % and 99 % lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gen = json.loads(compare.read_text())["rows"]
    planners = ("greedy", "generalist", "generalist+exchange", "rollout", "rollout+exchange")
    cols = [(k.replace("+", "\n+"), [r[k] for r in gen]) for k in planners if k in gen[0]]
    for path in runs:
        data = json.loads(path.read_text())
        name = LABELS.get(data["warm_start"], data["warm_start"])
        cols.append((f"{name} {data['limit_s']:.0f} s", [r["share"] for r in data["rows"]]))
    vals = [[100 * v for v in vs if v is not None and np.isfinite(v)] for _, vs in cols]
    fig, ax = plt.subplots(figsize=(max(7.5, 1.0 * len(cols)), 3.9))
    ax.boxplot(vals, showfliers=True)
    ticks = [f"{k}\n({len(v)} / {len(vs)})" for (k, vs), v in zip(cols, vals, strict=True)]
    ax.set_xticks(range(1, len(cols) + 1), ticks, fontsize=8)
    for y, style in ((98, "--"), (99, ":")):
        ax.axhline(y, ls=style, color="black", lw=1, label=f"{y} %")
    ax.set_ylabel("objective, % of exact")
    ax.set_title("held-out family members: planners and per-scenario trainings (feasible / members)")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=120)
    plt.close(fig)


def train_members(
    members: list[dict], todo: list[int], rows: list[dict], a: Any, out: Path, path: Path
) -> list:
    """Train on the ``todo`` members (Ray tasks, ``a.parallel`` at once), each row written to ``path``
    as its training ends; returns all rows."""
    import ray

    ray.init(
        address="local", num_cpus=a.parallel, include_dashboard=False, logging_level=logging.ERROR,
        log_to_driver=False, runtime_env={"env_vars": {"OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}},
    )  # fmt: skip
    try:
        task = ray.remote(_one_member).options(num_cpus=1, max_retries=0)
        refs = [task.remote(members[k], k, str(out / f"member-{k}"), a.limit, a.warm_start) for k in todo]
        while refs:
            done, refs = ray.wait(refs, num_returns=1)
            r = ray.get(done[0])
            rows = sorted([*rows, r], key=lambda x: x["member"])
            data = {"warm_start": a.warm_start, "limit_s": a.limit, "rows": rows}
            path.write_text(json.dumps(data, indent=1))
            fmt = lambda v: "infeasible" if v is None else f"{v:.2%}"  # noqa: E731
            print(
                f"member {r['member']:2d} N = {r['n_uavs']:2d}: {fmt(r['share'])} "
                f"(raw {fmt(r['raw_share'])}), greedy {fmt(r['greedy'])}, "
                f"{r['episodes']} episodes, kept {r['kept_episode']}"
                + (f", warm start {fmt(r['warm_share'])}" if r.get("warm_share") is not None else ""),
                flush=True,
            )
    finally:
        ray.shutdown()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", default="0-19", help="held-out members: A-B or a comma list")
    ap.add_argument("--limit", type=float, default=600.0, help="wall s of each training")
    ap.add_argument("--parallel", type=int, default=2)
    ap.add_argument("--warm-start", default="none", choices=("none", "rollout", "generalist", "best"))
    ap.add_argument("--heldout", default=str(HERE / "generalist_heldout.json"))
    ap.add_argument("--out", default="runs/per_scenario")
    ap.add_argument("--json")
    ap.add_argument("--png", help="the box plot (needs --compare)")
    ap.add_argument("--compare", help="a bench_generalist.py --json file: its planners in the box plot")
    ap.add_argument("--also", nargs="*", default=[], help="other runs' JSON files, boxes beside this one")
    a = ap.parse_args()
    if a.png and not a.compare:
        raise SystemExit(
            "--png draws beside a bench_generalist.py --json file's planners: add --compare FILE"
        )
    members = json.loads(Path(a.heldout).read_text())["members"]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    path = Path(a.json or out / "per_scenario.json")
    old = json.loads(path.read_text()) if path.is_file() else {"warm_start": a.warm_start, "rows": []}
    if old["warm_start"] != a.warm_start:
        raise SystemExit(
            f"{path} holds trainings with --warm-start {old['warm_start']}: pass it, or --json FILE"
        )
    todo = [k for k in _members(a.members, len(members)) if k not in {r["member"] for r in old["rows"]}]
    rows = train_members(members, todo, old["rows"], a, out, path) if todo else old["rows"]
    print(json.dumps(summary(rows), indent=1))
    if a.png:
        box_plot(Path(a.compare), [Path(f) for f in a.also] + [path], Path(a.png))
        print(f"wrote {a.png}")


if __name__ == "__main__":
    main()
