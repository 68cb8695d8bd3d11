"""``uav-twin evaluate PLAN``: score a plan's schedule with the one evaluator."""

from __future__ import annotations

import argparse
import json

from uav_twin.missions.plan import load_plan


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate",
        help="score a plan: battery, constraints C3.1/C3.2, objective",
        description="Score a plan's schedule with the one evaluator (twin.model.evaluate): per hour the "
        "UAVs serving, users served, harvest and energy used; the battery trajectory, the violations of "
        "C3.1 (service floor) and C3.2 (battery), and the objective. A periodic plan also says whether its "
        "day ends where it starts.",
    )
    p.add_argument("plan", help="plan.json")
    p.add_argument("--json", action="store_true", help="print the evaluation as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from uav_twin.twin.model.evaluate import steady_state_problems

    plan = load_plan(args.plan)
    ev = plan.evaluate()
    repeats = steady_state_problems(plan.start_batteries(), ev.battery_end_wh[-1], plan.schedule[-1])
    if args.json:
        extra = {"steady_state": not repeats} if plan.periodic else {}
        print(json.dumps({**ev.summary(), "feasible": ev.feasible, **extra}, indent=1))
        return 0
    print(f"{'hour':>4} {'serve':>5} {'served':>8} {'total':>8} {'rate':>6} {'harvest':>9} {'used':>9}")
    for t in range(plan.n_hours):
        print(
            f"{t:4d} {ev.n_serving[t]:5d} {ev.served_users[t]:8.0f} {ev.total_users[t]:8.0f} "
            f"{ev.service_rate[t]:6.1%} {ev.harvest_wh[t].sum():9.1f} {ev.consumption_wh[t].sum():9.1f}"
        )
    s = ev.summary()
    print(
        f"objective {s['objective']:.1f}  served {s['served_users']:.0f}  harvest {s['harvest_wh']:.0f} Wh  "
        f"used {s['consumption_wh']:.0f} Wh  C3.1 violations {len(ev.c31_violations)}  "
        f"C3.2 violations {len(ev.c32_violations)}  -> {'feasible' if ev.feasible else 'INFEASIBLE'}"
    )
    if plan.periodic:
        verdict = "yes, the day can be flown again tomorrow" if not repeats else f"NO: {repeats[0]}"
        print(f"steady state: {verdict}")
    return 0 if ev.feasible and not (plan.periodic and repeats) else 1
