"""The one evaluator of P3 schedules (paper problem P3, constraints C3.1 and C3.2).

Every planner's schedule, every plan's ``predicted`` block and the executor's summary are
scored here, from the schedule, the scenario and the P2 mapping alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uav_twin.twin.model.physics import GROUND, SERVE, TransitionTable, level_leg_delta_wh, transition_table
from uav_twin.twin.model.scenario import Scenario


@dataclass(frozen=True)
class Evaluation:
    """Outcome of a schedule.  Arrays: [hour] or [hour, uav]; energies in Wh."""

    battery_start_wh: NDArray[np.float64]  # [T, N] at the start of each hour
    battery_end_wh: NDArray[np.float64]  # [T, N] at the end of each hour
    battery_low_wh: NDArray[np.float64]  # [T, N] lowest point within each hour
    harvest_wh: NDArray[np.float64]  # [T, N] stored harvest
    consumption_wh: NDArray[np.float64]  # [T, N]
    n_serving: NDArray[np.int64]  # [T]
    served_users: NDArray[np.float64]  # [T]
    total_users: NDArray[np.float64]  # [T]
    objective: float
    c_energy: float
    c31_violations: list[tuple[int, int]] = field(default_factory=list)  # (hour, uav)
    c32_violations: list[int] = field(default_factory=list)  # hours
    empty_battery: list[tuple[int, int]] = field(default_factory=list)  # (hour, uav)
    end_target: list[str] = field(default_factory=list)  # why the day misses its end target (if any)

    @property
    def feasible(self) -> bool:
        return not (self.c31_violations or self.c32_violations or self.empty_battery or self.end_target)

    @property
    def service_rate(self) -> NDArray[np.float64]:
        """Served / total users per hour (1 where there are no users)."""
        tot = self.total_users
        return np.where(tot > 0, self.served_users / np.maximum(tot, 1e-12), 1.0)

    def to_predicted(self) -> dict[str, Any]:
        """The plan's ``predicted`` block (see missions/plan.schema.json)."""
        return {
            "battery_wh": np.round(self.battery_end_wh, 4).tolist(),
            "served_users": np.round(self.served_users, 4).tolist(),
            "harvest_wh": np.round(self.harvest_wh.sum(axis=1), 4).tolist(),
            "consumption_wh": np.round(self.consumption_wh.sum(axis=1), 4).tolist(),
            "objective": round(float(self.objective), 4),
            "feasible": self.feasible,
            "c31_violations": [list(v) for v in self.c31_violations],
            "c32_violations": list(self.c32_violations),
        }

    def summary(self) -> dict[str, float]:
        return {
            "objective": float(self.objective),
            "served_users": float(self.served_users.sum()),
            "harvest_wh": float(self.harvest_wh.sum()),
            "consumption_wh": float(self.consumption_wh.sum()),
            "c31_violations": float(len(self.c31_violations)),
            "c32_violations": float(len(self.c32_violations)),
        }


def evaluate(
    scenario: Scenario,
    schedule: ArrayLike,
    served_users: ArrayLike,
    total_users: ArrayLike,
    *,
    table: TransitionTable | None = None,
    initial_wh: ArrayLike | None = None,
    initial_level: ArrayLike | None = None,
    start_hour: int = 0,
    level_m: ArrayLike | None = None,
    capacity_wh: ArrayLike | None = None,
    end_target_wh: ArrayLike | None = None,
) -> Evaluation:
    """Score ``schedule`` [T, N] (0 ground, 1 serve, 2 charge).

    ``served_users[t][m]`` is P2's users served in hour t by m serving UAVs (m = 0..N or
    more); ``total_users[t]`` the users present.  The objective is
    sum_t [ served_t + C * (harvest_t - consumption_t) ] with C = ``service.c_energy``.
    ``start_hour``/``initial_*`` evaluate a tail of the day from a measured state.
    ``level_m[t, i]`` (optional) is the distance UAV i flies level at the serving altitude in hour
    t (to its P2 position); it costs level-flight instead of hover power for that time (A5).
    ``capacity_wh`` [N] (optional): what each battery holds at most, Wh (a capacity fault); charging
    clips there instead of at the scenario's capacity.
    ``end_target_wh`` [N] (optional, a steady-state day's start): the day must also end on the ground
    with its sorted batteries dominating these (:func:`steady_state_problems`); ``end_target`` says
    why it does not, and such a day is not feasible.
    """
    sched = np.asarray(schedule, dtype=np.int64)
    if sched.ndim != 2:
        raise ValueError("schedule must be [hours, uavs]")
    T, N = sched.shape
    tab = table if table is not None else transition_table(scenario)
    mapping = np.asarray(served_users, dtype=float)
    total = np.asarray(total_users, dtype=float)[start_hour : start_hour + T]
    mapping = mapping[start_hour : start_hour + T]

    e = (
        np.full(N, float(scenario.battery.initial_wh))
        if initial_wh is None
        else np.asarray(initial_wh, dtype=float).copy()
    )
    prev = np.full(N, GROUND, dtype=np.int64) if initial_level is None else np.asarray(initial_level)
    starts = np.empty((T, N))
    ends = np.empty((T, N))
    lows = np.empty((T, N))
    harv = np.empty((T, N))
    used = np.empty((T, N))
    legs = None if level_m is None else level_leg_delta_wh(scenario, np.asarray(level_m, dtype=float))
    for k in range(T):
        starts[k] = e
        e, harv[k], used[k], lows[k] = tab.step(start_hour + k, prev, sched[k], e, capacity_wh)
        if legs is not None:
            # Level legs happen at the serving level, where nothing is harvested: no clipping.
            e = e - legs[k]
            used[k] = used[k] + legs[k]
        ends[k] = e
        prev = sched[k]

    n_srv = (sched == SERVE).sum(axis=1)
    m = np.minimum(n_srv, mapping.shape[1] - 1)
    served = mapping[np.arange(T), m]
    tol = 1e-9
    c31 = [
        (start_hour + int(t), int(i))
        for t, i in zip(*np.nonzero(ends < tab.e_min_wh[sched] - tol), strict=True)
    ]
    c32 = [start_hour + int(t) for t in np.nonzero(served < scenario.service.p_min * total - tol)[0]]
    empty = [(start_hour + int(t), int(i)) for t, i in zip(*np.nonzero(lows < -tol), strict=True)]
    C = scenario.service.c_energy
    objective = float(np.sum(hour_objective(scenario, served, harv.sum(axis=1), used.sum(axis=1))))
    return Evaluation(
        battery_start_wh=starts,
        battery_end_wh=ends,
        battery_low_wh=lows,
        harvest_wh=harv,
        consumption_wh=used,
        n_serving=n_srv,
        served_users=served,
        total_users=total,
        objective=objective,
        c_energy=C,
        c31_violations=c31,
        c32_violations=c32,
        empty_battery=empty,
        end_target=[] if end_target_wh is None else steady_state_problems(end_target_wh, e, sched[-1]),
    )


def hour_objective(scenario: Scenario, served: ArrayLike, stored_wh: ArrayLike, used_wh: ArrayLike) -> Any:
    """P3's objective of an hour (elementwise over hours or batches): served users plus C times the
    fleet's stored harvest minus its consumption, Wh (C = ``service.c_energy``).  Every objective in
    uav-twin is this one: the evaluator's, the executor's measured day, the re-plan forecast's and the
    P3 environment's."""
    s, h, u = (np.asarray(x, dtype=float) for x in (served, stored_wh, used_wh))
    return s + scenario.service.c_energy * (h - u)


def min_serving(served_users: ArrayLike, total_users: ArrayLike, p_min: float) -> NDArray[np.int64]:
    """Per hour, the fewest serving UAVs whose served users reach ``p_min`` (-1 if none do)."""
    mp = np.asarray(served_users, dtype=float)
    tot = np.asarray(total_users, dtype=float)
    ok = mp >= p_min * tot[:, None] - 1e-9
    first = np.argmax(ok, axis=1)
    return np.where(ok.any(axis=1), first, -1).astype(np.int64)


def steady_state_problems(
    start_wh: ArrayLike, end_wh: ArrayLike, end_level: ArrayLike, tol: float = 1e-6
) -> list[str]:
    """Why a day cannot be flown again tomorrow by the same (identical) UAVs; empty when it can.

    A steady-state day starts on the ground and ends on the ground, and for every battery level k
    at least as many UAVs end at or above k as started at or above k: the sorted end batteries
    dominate the sorted start batteries (``start_wh`` / ``end_wh`` [N], Wh; ``end_level`` [N] the
    last hour's levels)."""
    s = np.sort(np.asarray(start_wh, dtype=float))[::-1]
    e = np.sort(np.asarray(end_wh, dtype=float))[::-1]
    out = [f"uav{i} ends the day in the air" for i in np.flatnonzero(np.asarray(end_level) != GROUND)]
    short = np.flatnonzero(e < s - tol)
    if short.size:
        k = int(short[0])
        out.append(
            f"the {k + 1}. fullest UAV ends at {e[k]:.1f} Wh, below the {k + 1}. fullest start {s[k]:.1f} Wh"
        )
    return out


def misses_end_target(
    target_wh: ArrayLike, end_wh: ArrayLike, end_level: ArrayLike, tol: float = 1e-6
) -> NDArray[np.bool_]:
    """[B]: the rows of a batch whose day cannot be flown again from ``target_wh`` [N]: in the air
    at the end, or sorted end batteries ``end_wh`` [B, N] not dominating the sorted target (the
    test of :func:`steady_state_problems`, for many days at once)."""
    s = np.sort(np.asarray(target_wh, dtype=float))[::-1]
    e = -np.sort(-np.asarray(end_wh, dtype=float), axis=1)
    return (e < s - tol).any(axis=1) | (np.asarray(end_level) != GROUND).any(axis=1)


def next_day_order(start_wh: ArrayLike, end_wh: ArrayLike) -> list[int]:
    """Tomorrow's roles for a steady-state day: entry i is the UAV whose plan UAV i flies tomorrow
    (the j-th fullest at the end of the day takes the j-th fullest start)."""
    by_end = np.argsort(-np.asarray(end_wh, dtype=float), kind="stable")
    by_start = np.argsort(-np.asarray(start_wh, dtype=float), kind="stable")
    out = np.empty(by_end.size, dtype=np.int64)
    out[by_end] = by_start
    return [int(v) for v in out]
