"""Figures of the seed paper for P3: Fig. 2 (day dynamics) and Fig. 4 (plans).

    .venv/bin/python tools/p3_figures.py --out runs/figures [--mapping FILE] [--ddpg DIR ...]
    .venv/bin/python tools/p3_figures.py --out runs/figures --bench bench_p3.json


fig2_dynamics.png: (a) hourly radiation above the clouds and the charging rate at H_Chg;
(b) users per hour and the minimum serving UAVs for p_min (from the P2 mapping).
fig4_plans.png: (a) hourly serving UAVs against the minimum, (b) accumulated served users,
for N = 16 and 17 and several energy weights.  The paper varies DDPG's (c1, c2), which act
as its weight C; here each curve is the exact planner's optimum at C = c (and any DDPG model
given with --ddpg, labelled by its folder), all scored by twin.model.evaluate.
p3_quality.png (``--bench``, from ``bench/bench_p3.py --json``; only this figure): each planner's
objective as a share of the exact plan's in every bench case, with the 97 % target.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from uav_twin.policies.common.problem import make_problem
from uav_twin.policies.planners import default_mapping, make_schedule
from uav_twin.twin.model import physics as P  # noqa: N812
from uav_twin.twin.model.mapping import load_mapping
from uav_twin.twin.model.scenario import Scenario


def fig2(scenario: Scenario, mapping, out: Path) -> None:
    import matplotlib.pyplot as plt

    p = make_problem(scenario, mapping)
    T = p.n_hours
    hours = np.arange(T)
    tt = np.linspace(0, T, 24 * 30 + 1)
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5.2))
    a.plot(tt, P.irradiance(scenario, tt), color="tab:orange", label="radiation $I_{rad}$ (W/m$^2$)")
    a.set_ylabel("W/m$^2$")
    a2 = a.twinx()
    a2.bar(
        hours + 0.5,
        p.table.harvest_wh[:, P.CHARGE, P.CHARGE],
        width=0.8,
        alpha=0.4,
        label="charging rate (Wh/h)",
    )
    a2.axhline(P.hover_power(scenario), color="k", ls=":", lw=1, label="hold power at $H_{Chg}$")
    a2.set_ylabel("Wh per hour at $H_{Chg}$")
    a.set_title("(a) solar radiation and charging rate")
    h1, l1 = a.get_legend_handles_labels()
    h2, l2 = a2.get_legend_handles_labels()
    a.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
    b.plot(hours, p.total, "o-", label="users")
    b.set_ylabel("users")
    b2 = b.twinx()
    b2.bar(
        hours,
        np.maximum(p.min_serving, 0),
        color="tab:red",
        alpha=0.5,
        label=f"min serving UAVs (p_min {scenario.service.p_min})",
    )
    b2.set_ylabel("UAVs")
    b.set_xlabel(scenario.site.hour_label)
    b.set_title("(b) user demand and minimum serving UAVs")
    h1, l1 = b.get_legend_handles_labels()
    h2, l2 = b2.get_legend_handles_labels()
    b.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(out / "fig2_dynamics.png", dpi=120)
    plt.close(fig)


def fig4(
    scenario: Scenario, mapping, out: Path, cs: list[float], ddpg: list[str], time_limit: float
) -> list[str]:
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5.6))
    lines = []
    mins = None
    for n in (16, 17):
        for c in cs:
            s = scenario.override(**{"fleet.n_uavs": n, "service.c_energy": c})
            sched, _ = make_schedule("exact", s, mapping, time_limit=time_limit)
            prob = make_problem(s, mapping)
            ev = prob.evaluate(sched)
            mins = prob.min_serving
            lab = f"exact N={n} C={c}"
            a.step(np.arange(prob.n_hours), ev.n_serving, where="post", label=lab, lw=1.2)
            b.plot(np.cumsum(ev.served_users), label=lab, lw=1.2)
            lines.append(f"{lab}: objective {ev.objective:.1f}, served {ev.served_users.sum():.0f}")
    for d in ddpg:
        from uav_twin.policies.actor.model import load_meta

        meta = load_meta(d)
        s = Scenario.from_dict(meta.scenario) if meta.scenario else scenario
        sched, _ = make_schedule("ddpg", s, mapping, model=d)
        ev = make_problem(s, mapping).evaluate(sched)
        lab = f"ddpg {Path(d).name} N={meta.n_uavs}"
        a.step(np.arange(len(ev.n_serving)), ev.n_serving, where="post", ls="--", label=lab)
        b.plot(np.cumsum(ev.served_users), ls="--", label=lab)
        lines.append(f"{lab}: objective {ev.objective:.1f}, served {ev.served_users.sum():.0f}")
    if mins is not None:
        a.bar(
            np.arange(len(mins)) + 0.5,
            np.maximum(mins, 0),
            color="0.8",
            width=0.9,
            label="minimum (p_min)",
            zorder=0,
        )
    a.set_ylabel("serving UAVs")
    a.set_title("(a) hourly serving UAVs")
    a.legend(fontsize=6, ncol=2)
    b.set_ylabel("served users (accumulated)")
    b.set_xlabel(scenario.site.hour_label)
    b.set_title("(b) accumulated served users")
    b.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "fig4_plans.png", dpi=120)
    plt.close(fig)
    return lines


QUALITY_SERIES = (  # (bench row key, label)
    ("greedy", "greedy"),
    ("ddpg", "ddpg (actor alone)"),
    ("rollout", "rollout (greedy base)"),
    ("ddpg_refine", "ddpg --refine"),
)


def fig_quality(rows: list[dict], out: Path) -> Path:
    """Grouped bars: objective / exact objective per bench case and planner (None: infeasible or not run)."""
    import matplotlib.pyplot as plt

    if not rows or not all(isinstance(r, dict) and {"N", "C", "drag", "exact"} <= r.keys() for r in rows):
        raise ValueError("expected the list of quality rows that bench/bench_p3.py --json writes")
    series = [(k, lab) for k, lab in QUALITY_SERIES if any(r.get(k) is not None for r in rows)]
    x = np.arange(len(rows))
    w = 0.8 / max(1, len(series))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(rows) + 2), 4.0))
    for j, (k, lab) in enumerate(series):
        v = [100.0 * r[k] / r["exact"] if r.get(k) is not None else np.nan for r in rows]
        ax.bar(x + (j - (len(series) - 1) / 2) * w, v, width=w, label=lab)
    ax.axhline(97.0, color="k", ls="--", lw=0.8, label="97 % target")
    ax.set_xticks(
        x, [f"N={r['N']} C={r['C']}\n{'drag' if r['drag'] else 'no drag'}" for r in rows], fontsize=7
    )
    lo = min(100.0 * r[k] / r["exact"] for r in rows for k, _ in series if r.get(k) is not None)
    ax.set_ylim(max(0.0, np.floor(lo) - 1.0), 100.5)
    ax.set_ylabel("objective, % of exact")
    ax.set_title("P3 planners against the exact optimum (bench_p3.py)")
    ax.legend(fontsize=7, ncol=5, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "p3_quality.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/figures")
    ap.add_argument("--mapping")
    ap.add_argument("--c", type=float, nargs="+", default=[0.05, 0.1, 0.5], help="energy weights C")
    ap.add_argument("--ddpg", nargs="*", default=[], help="trained model folders to add to Fig. 4")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--bench", help="bench_p3.py --json rows: draw p3_quality.png only")
    a = ap.parse_args(argv)
    out = Path(a.out)
    if a.bench:
        import json

        try:
            rows = json.loads(Path(a.bench).read_text(encoding="utf-8"))
            print(f"wrote {fig_quality(rows, out)}")
        except (OSError, ValueError) as err:
            msg = str(err).splitlines()[0] if str(err) else type(err).__name__
            print(
                f"p3_figures: error: {a.bench}: {msg} (make it with bench/bench_p3.py --json)",
                file=sys.stderr,
            )
            return 2
        return 0
    out.mkdir(parents=True, exist_ok=True)
    s = Scenario()
    mapping = load_mapping(a.mapping) if a.mapping else default_mapping(17)[0]
    fig2(s, mapping, out)
    for line in fig4(s, mapping, out, a.c, a.ddpg, a.time_limit):
        print(line)
    print(f"wrote {out / 'fig2_dynamics.png'} and {out / 'fig4_plans.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
