"""Plans of several days on end: a chain of days, each ending where tomorrow's steady state starts.

A K-day horizon (``fleet.n_hours = 24 K``) is planned one day at a time, in order.  For each day
``d`` the planner first finds that day's steady-state start ``S_d`` (the start batteries of a day
that ends at least as full, :mod:`policies.exact.periodic`; days with equal tables share one).
Then, from the batteries the previous day ended with:

* when they are today's ``S_d`` (to ``START_TOL_WH``) and tomorrow starts from the same ``S``, the
  fleet flies the steady-state day (the k-th fullest UAV takes the k-th fullest start's plan): it
  ends at least as full as it started, so the chain can go on forever;
* otherwise the exact planner plans the day with the end constraint "on the ground, dominating
  ``S_{d+1}``" (``end_target_wh`` of :func:`policies.exact.solve_exact`), the best day that keeps
  tomorrow sustainable; where even that is impossible, the best day without it (the day's
  ``target_met`` is then false).  Other planners plan the day from its start and the chain
  notes whether it reached the target.

``periodic``: the chain starts at ``S_0`` and its last day targets ``S_0`` again, so the whole
K-day plan repeats; otherwise the last day targets the steady start of a day like itself.  The
whole schedule is scored once, by the one evaluator, from the chain's start.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.twin.model.errors import UavTwinError

START_TOL_WH = 1.0  # a start this close to the steady state's (each sorted battery) flies it as it is


@dataclass(frozen=True)
class SteadyRole:
    """One day's steady state: its start batteries [N] (Wh) and schedule [24, N]."""

    start_wh: NDArray[np.float64]
    schedule: NDArray[np.int64]


SteadyOf = Callable[[P3Problem], "SteadyRole | None"]
DayOf = Callable[[P3Problem, "NDArray[np.float64] | None"], tuple[NDArray[np.int64], dict[str, Any]]]


def day_key(p: P3Problem) -> bytes:
    """Days with equal tables, users and floors (to 1e-6 Wh) have the same steady state."""
    t = p.table
    parts = (t.used_wh, t.harvest_wh, t.peak_wh, t.low_wh, p.served, p.total)
    return b"".join(np.ascontiguousarray(np.round(a, 6)).tobytes() for a in parts)


def assign_roles(start_wh: NDArray[np.float64], role_wh: NDArray[np.float64]) -> NDArray[np.int64]:
    """[N] the role (a UAV of the steady-state day) each UAV takes: fullest UAV, fullest role."""
    order = np.argsort(-np.asarray(start_wh), kind="stable")
    roles = np.argsort(-np.asarray(role_wh), kind="stable")
    out = np.empty(len(order), dtype=np.int64)
    out[order] = roles
    return out


def plan_days(
    problem: P3Problem,
    steady_of: SteadyOf,
    day_of: DayOf,
    *,
    periodic: bool = False,
    progress: Callable[[str], None] | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.float64], list[dict[str, Any]]]:
    """(schedule [T, N], the chain's start batteries [N] Wh, one record per day) of ``problem``'s days.

    ``steady_of(day)``: that day's steady state (None: it has none, for this fleet);
    ``day_of(day, target_wh)``: a day planned from ``day.start_wh`` ending on the ground dominating
    ``target_wh`` (None: no target), with its figures (``target_met``).  Raises
    :class:`UavTwinError` naming the first day that cannot be flown."""
    K = problem.n_days
    days = [problem.day(d) for d in range(K)]
    cache: dict[bytes, SteadyRole | None] = {}

    def steady(d: int) -> SteadyRole | None:
        key = day_key(days[d])
        if key not in cache:
            cache[key] = steady_of(days[d])
        return cache[key]

    first = steady(0)
    if periodic and first is None:
        raise UavTwinError(
            f"no steady state on {days[0].scenario.site.date} for N = {problem.n_uavs} (a larger fleet: "
            "'uav-twin size')"
        )
    start0 = first.start_wh.copy() if periodic and first is not None else problem.initial_wh.copy()
    start = start0.copy()
    rows: list[NDArray[np.int64]] = []
    records: list[dict[str, Any]] = []
    for d in range(K):
        t0 = time.perf_counter()
        today = days[d].starting_from(start)
        here = steady(d)
        after = steady(min(d + 1, K - 1))
        nxt = start0 if periodic and d == K - 1 else None if after is None else after.start_wh
        rec: dict[str, Any] = {"day": d, "date": today.scenario.site.date}
        if (
            here is not None
            and nxt is not None
            and np.array_equal(np.sort(nxt), np.sort(here.start_wh))
            and np.allclose(np.sort(start), np.sort(here.start_wh), atol=START_TOL_WH)
        ):
            sched = here.schedule[:, assign_roles(start, here.start_wh)]
            rec.update(kind="steady", target_met=True)
        else:
            sched, extra = day_of(today, nxt)
            rec.update(kind="planned", **extra)
        ev = today.evaluate(sched)
        end = np.minimum(ev.battery_end_wh[-1], problem.table.capacity_wh)
        rec.update(
            objective=float(ev.objective),
            feasible=bool(ev.feasible),
            start_wh=[float(v) for v in start],
            end_wh=[float(v) for v in end],
            target_wh=None if nxt is None else [float(v) for v in nxt],
            plan_time_s=time.perf_counter() - t0,
        )
        records.append(rec)
        rows.append(np.asarray(sched, dtype=np.int64))
        if progress is not None:
            low = "" if rec["target_met"] else " (below the steady start)"
            progress(
                f"day {d + 1}/{K} ({rec['date']}): {rec['kind']}, objective {ev.objective:.1f}, ends "
                f"{end.min():.0f}-{end.max():.0f} Wh{low}"
            )
        start = end
    return np.concatenate(rows, axis=0), start0, records


def _exact_options(kw: dict[str, Any]) -> dict[str, Any]:
    """The exact planner's options from ``make_schedule``'s keywords (its defaults where absent)."""
    return {
        "bin_wh": float(kw.get("bin_wh", 2.0)),
        "time_limit": float(kw.get("time_limit", 120.0)),
        "threads": int(kw.get("threads", 1)),
    }


def exact_day_of(kw: dict[str, Any]) -> DayOf:
    """The exact planner's day for :func:`plan_days`: with the end target, else without it."""
    from uav_twin.policies.exact import solve_exact

    opts = _exact_options(kw)

    def day(p: P3Problem, target: NDArray[np.float64] | None) -> tuple[NDArray[np.int64], dict[str, Any]]:
        res = solve_exact(p, end_target_wh=target, **opts) if target is not None else None
        met = res is not None and res.schedule is not None
        if not met:
            res = solve_exact(p, **opts)
        if res.schedule is None:
            e = p.initial_wh
            raise UavTwinError(
                f"no feasible plan for the day of {p.scenario.site.date} from the batteries it starts with "
                f"({e.min():.0f}-{e.max():.0f} Wh, {res.status}): a larger fleet ('uav-twin size') or "
                "fuller start batteries"
            )
        return res.schedule, {"target_met": met, "status": res.status}

    return day


def exact_steady_of(kw: dict[str, Any]) -> SteadyOf:
    """The exact planner's steady-state day for :func:`plan_days`."""
    from uav_twin.policies.exact import solve_exact

    def steady(p: P3Problem) -> SteadyRole:
        res = solve_exact(p, bound=False, explain=False, periodic=True, **_exact_options(kw))
        if res.schedule is None or res.start_wh is None:
            return None
        return SteadyRole(start_wh=np.asarray(res.start_wh, dtype=float), schedule=res.schedule)

    return steady
