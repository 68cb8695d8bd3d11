"""One interface for every P3 planner: scenario + P2 mapping in, schedule [T, N] out.

    schedule, info = make_schedule("exact", scenario, mapping)

``info`` always holds the evaluator's summary of the schedule (``objective``, served users,
harvest, consumption, violation counts, ``feasible``) plus the planner's own figures.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem, make_problem
from uav_twin.policies.common.synthetic import synthetic_mapping
from uav_twin.policies.rollout.fortified import GREEDY_STARTS
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.mapping import ServiceMap, load_mapping
from uav_twin.twin.model.scenario import Scenario

POLICIES = ("exact", "ddpg", "greedy", "rollout")
ROLLOUT_STARTS = GREEDY_STARTS  # greedy bases (extra servers over the floor) the rollout planner starts from
DATA_DIR = Path(__file__).resolve().parent / "data"
DEFAULT_MAPPING = DATA_DIR / "default_mapping.json"
DEFAULT_DDPG_MODEL = DATA_DIR / "ddpg_default"
#: the shipped generalist (``--model family``): one actor for the shipped family of scenarios
FAMILY_DDPG_MODEL = DATA_DIR / "ddpg_family"
#: the shipped steady-state actor (``--model steady``): the paper's scenario at N = 21, ``--periodic``
STEADY_DDPG_MODEL = DATA_DIR / "ddpg_steady"
#: the shipped models a ``--model`` name stands for
SHIPPED_MODELS = {"family": FAMILY_DDPG_MODEL, "steady": STEADY_DDPG_MODEL}


def default_mapping(n_uavs: int) -> tuple[ServiceMap, str]:
    """The shipped P2 mapping for the default scenario, or (until P2 ships one) a synthetic one.

    Returns (mapping, where it came from).
    """
    if DEFAULT_MAPPING.is_file():
        return load_mapping(DEFAULT_MAPPING), "policies/data/default_mapping.json (shipped)"
    return synthetic_mapping(max(n_uavs, 17)), "synthetic (policies.common.synthetic; P2 mapping not shipped)"


def make_schedule(
    policy: str,
    scenario: Scenario,
    mapping: ServiceMap,
    *,
    problem: P3Problem | None = None,
    periodic: bool = False,
    **kw: Any,
) -> tuple[NDArray[np.int64], dict[str, Any]]:
    """Plan the day with ``policy`` ('exact', 'ddpg', 'greedy' or 'rollout').

    Keywords: exact: ``bin_wh``, ``time_limit``, ``threads``, ``bound``, ``concurrent_bound`` (the
    bound on a second core, default True); ddpg: ``model`` (dir, default the shipped model;
    "family" the shipped generalist, "steady" the shipped steady-state
    actor), ``repair`` ('none', 'floor', 'promote', 'promote-rollout';
    default: the model's own training mode), ``samples`` (best of K noisy rollouts, default 0), ``refine``
    (True: improve the actor's day by fortified rollout with the actor as base, see
    :mod:`policies.rollout`); greedy: ``extra_serving``; rollout: ``starts`` (greedy bases by
    extra servers, default :data:`ROLLOUT_STARTS`; the best improved day is kept), ``passes``,
    ``progress`` (a callable given one line per pass).
    ``exchange`` (any planner, default False): the day then improved by pairwise exchange
    (:mod:`policies.exchange`: which UAV flies which part of the day, the hourly counts kept);
    ``info["exchange_moves"]`` and ``info["exchange_gain"]`` (objective) say what it changed.
    ``periodic``: a steady-state day (it ends on the ground at least as full as it starts, so it
    can be flown forever); ``info["start_wh"]`` [N] is then its start batteries and
    ``info["next_day"]`` which UAV takes which start tomorrow (:func:`twin.model.evaluate.next_day_order`).
    The exact planner chooses the start batteries (:mod:`policies.exact.periodic`), the others fly
    their day until it repeats (:mod:`policies.common.steady`).
    Raises :class:`UavTwinError` when no feasible plan exists (exact) or the model does not fit.
    """
    if policy not in POLICIES:
        raise UavTwinError(f"unknown policy '{policy}' (choose one of {', '.join(POLICIES)})")
    prob = problem or make_problem(scenario, mapping)
    exchange = bool(kw.pop("exchange", False))
    t0 = time.perf_counter()
    info: dict[str, Any] = {"policy": policy}
    if prob.n_hours > 24:
        sched, start = _multi_day(policy, prob, kw, info, periodic)
        prob = prob.starting_from(start)
    elif periodic and policy != "exact":
        day_info: dict[str, Any] = {}

        def day(p: P3Problem) -> NDArray[np.int64]:
            day_info.clear()
            return _plan_day(policy, p, kw, day_info)

        steady = _steady_day(policy, prob, day, kw)
        prob, sched = prob.starting_from(steady.start_wh), steady.schedule
        info.update(day_info, steady_days=steady.days)
    else:
        sched = _plan_day(policy, prob, kw, info, periodic=periodic)
        if periodic:
            prob = prob.starting_from(np.asarray(info["start_wh"], dtype=float))
    alternatives = info.pop("alternatives", [])
    if exchange:
        ex_prob = prob.steady_from(prob.initial_wh) if periodic else prob
        sched = _exchange(ex_prob, [sched, *alternatives], info)
    info["plan_time_s"] = time.perf_counter() - t0
    ev = prob.evaluate(sched)
    info.update(ev.summary())
    info["feasible"] = ev.feasible
    if periodic:
        from uav_twin.twin.model.evaluate import next_day_order, steady_state_problems

        start = prob.initial_wh
        info.update(
            periodic=True,
            start_wh=[float(v) for v in start],
            next_day=next_day_order(start, ev.battery_end_wh[-1]),
            steady_state=not steady_state_problems(start, ev.battery_end_wh[-1], sched[-1]),
        )
    return sched, info


def _exchange(prob: P3Problem, days: list[NDArray[np.int64]], info: dict[str, Any]) -> NDArray[np.int64]:
    """The best of ``days`` (the planner's day, then its runners-up) each improved by pairwise
    exchange on ``prob`` (a steady day's keeps its end target); the figures are the kept one's."""
    from uav_twin.policies.exchange import exchange_schedule

    best = None
    for k, day in enumerate(days):
        res = exchange_schedule(prob, day)
        if best is None or res.objective > best[1].objective:
            best = (k, res)
    k, res = best
    gain = res.objective - res.start_objective if np.isfinite(res.start_objective) else 0.0
    info.update(exchange_moves=res.moves, exchange_gain=round(float(gain), 4), exchange_s=res.wall_s)
    if len(days) > 1:
        info["exchange_of"] = "planned day" if k == 0 else "runner-up"
    return res.schedule


def _steady_day(policy: str, prob: P3Problem, day: Any, kw: dict[str, Any]) -> Any:
    """A steady-state day for a planner other than exact (:mod:`policies.common.steady`): greedy by
    flying its day until it repeats; rollout from greedy's steady-state start under the end target; an
    actor trained with ``start_battery = "steady"`` from the start it was trained from, under the
    end target; any other actor by flying its day until it repeats."""
    from uav_twin.policies.common.steady import steady_day_from, steady_state_day
    from uav_twin.policies.greedy import greedy_schedule

    if policy == "rollout":
        start = steady_state_day(prob, greedy_schedule, name="greedy (the rollout's steady start)").start_wh
        return steady_day_from(prob, day, start, name=policy)
    if policy == "ddpg":
        from uav_twin.policies.actor.model import load_meta

        meta = load_meta(_ddpg_model(kw))
        if meta.steady_start_wh is not None and len(meta.steady_start_wh) == prob.n_uavs:
            return steady_day_from(prob, day, np.asarray(meta.steady_start_wh), scales=(1.0,), name=policy)
    return steady_state_day(prob, day, name=policy)


def _multi_day(
    policy: str, prob: P3Problem, kw: dict[str, Any], info: dict[str, Any], periodic: bool
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """A chain of days (:mod:`policies.multiday`): (schedule [T, N], its start batteries [N])."""
    from uav_twin.policies import multiday

    if policy == "ddpg":
        raise UavTwinError(
            "the ddpg actor plans one 24-hour day: plan several days with --policy exact, greedy or rollout"
        )
    if policy == "exact":
        steady_of, day_of = multiday.exact_steady_of(kw), multiday.exact_day_of(kw)
    else:

        def steady_of(p: P3Problem) -> multiday.SteadyRole | None:
            try:
                sched, dinfo = make_schedule(policy, p.scenario, None, problem=p, periodic=True, **kw)  # type: ignore[arg-type]
            except UavTwinError:
                return None  # this planner finds no steady state for the day
            return multiday.SteadyRole(np.asarray(dinfo["start_wh"], dtype=float), sched)

        def day_of(p: P3Problem, target: Any) -> tuple[NDArray[np.int64], dict[str, Any]]:
            from uav_twin.twin.model.evaluate import steady_state_problems

            sched = _plan_day(policy, p, kw, {})
            end = p.evaluate(sched).battery_end_wh[-1]
            return sched, {"target_met": target is None or not steady_state_problems(target, end, sched[-1])}

    sched, start, records = multiday.plan_days(
        prob, steady_of, day_of, periodic=periodic, progress=kw.get("progress")
    )
    info.update(days=records, n_days=len(records))
    if periodic:
        info["start_wh"] = [float(v) for v in start]
    return sched, start


def _plan_day(
    policy: str, prob: P3Problem, kw: dict[str, Any], info: dict[str, Any], periodic: bool = False
) -> NDArray[np.int64]:
    """One planner's day for ``prob`` (from its start batteries); its own figures go to ``info``."""
    if policy == "greedy":
        from uav_twin.policies.greedy import greedy_schedule

        return greedy_schedule(prob, extra_serving=int(kw.get("extra_serving", 0)))
    if policy == "rollout":
        return _rollout_day(prob, kw, info)
    if policy == "exact":
        return _exact_day(prob, kw, info, periodic)
    from uav_twin.policies.actor.plan import ddpg_schedule

    sched, dinfo = ddpg_schedule(
        prob,
        _ddpg_model(kw),
        repair=kw.get("repair"),
        samples=int(kw.get("samples", 0)),
        refine=bool(kw.get("refine")),
    )
    info.update(dinfo)
    return sched


def model_folder(model: str | Path | None) -> Path | str:
    """A ``--model`` value as a folder: None the default model, a :data:`SHIPPED_MODELS` name that
    shipped model, anything else itself."""
    if model is None:
        return DEFAULT_DDPG_MODEL
    return SHIPPED_MODELS.get(str(model), model)


def _ddpg_model(kw: dict[str, Any]) -> Path | str:
    """The actor's folder of ``kw["model"]`` (:func:`model_folder`)."""
    return model_folder(kw.get("model") or None)


def _rollout_day(prob: P3Problem, kw: dict[str, Any], info: dict[str, Any]) -> NDArray[np.int64]:
    from uav_twin.policies.rollout.fortified import best_of_greedy_starts, finite_or_none

    starts = tuple(int(x) for x in kw.get("starts", ROLLOUT_STARTS))
    if not starts or min(starts) < 0:
        raise UavTwinError(f"rollout: starts must be extra-server counts >= 0, got {starts}")
    say = kw.get("progress")  # say(line) after each pass, e.g. print to stderr
    tell = None if say is None else (lambda x, k, v: say(f"rollout: greedy +{x}, pass {k}: {v:.1f}"))
    k, runs = best_of_greedy_starts(prob, starts, passes=int(kw.get("passes", 6)), progress=tell)
    info.update(
        starts=list(starts),
        start_objectives=[finite_or_none(r.history[-1]) for r in runs],
        best_start=starts[k],
        **runs[k].info(),
    )
    return runs[k].schedule


def _exact_day(
    prob: P3Problem, kw: dict[str, Any], info: dict[str, Any], periodic: bool
) -> NDArray[np.int64]:
    from uav_twin.policies.exact import solve_exact

    res = solve_exact(
        prob,
        bin_wh=float(kw.get("bin_wh", 2.0)),
        time_limit=float(kw.get("time_limit", 120.0)),
        threads=int(kw.get("threads", 1)),
        bound=bool(kw.get("bound", True)),
        concurrent_bound=bool(kw.get("concurrent_bound", True)),
        periodic=periodic,
    )
    info.update(
        status=res.status,
        bound=res.bound,
        gap=res.gap,
        bin_wh=res.info.get("bin_wh"),
        arcs=res.n_arcs,
        infeasible_hours=res.infeasible_hours,
    )
    if res.schedule is None:
        raise UavTwinError(res.message or f"exact planner found no plan ({res.status})")
    if periodic:
        info["start_wh"] = [float(v) for v in res.start_wh]
    return res.schedule
