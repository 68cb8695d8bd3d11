"""The rest of the day from a measured state: which constraint breaks, and when.

The executor forecasts the rest of the day at each hour's end once the measured state deviates from
the plan (a battery off by more than 1 % of capacity, a battery fault reported by the vehicle), and
re-planners compare their candidates with it.  The forecast is the one evaluator
(:func:`twin.model.evaluate.evaluate` with ``start_hour`` / ``initial_wh`` / ``initial_level`` and each
battery's capacity now: after a capacity fault, charging clips at what it can hold).  A UAV whose
battery failed stays on the ground.

A *replanner* (the ``replanner`` of ``missions.executor.run_plan``) is a callable

    replanner(scenario, served, total, start_hour, initial_wh, initial_level, capacity_wh, failed)
        -> schedule [T - h, N]

(``served`` [T][N+1] and ``total`` [T] are the plan's whole-day P2 tables; the schedule it returns
covers hours ``start_hour .. T-1``); ``uav-twin run --replan`` passes
:func:`policies.replan.replan_rest_of_day`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uav_twin.twin.model import physics
from uav_twin.twin.model.evaluate import evaluate
from uav_twin.twin.model.scenario import Scenario

Replanner = Callable[..., Any]


@dataclass
class Forecast:
    """The rest of the day (hours ``start_hour`` ..) under ``schedule`` from a measured state."""

    start_hour: int
    schedule: NDArray[np.int64]  # [T', N] as it will be flown (failed UAVs on the ground)
    battery_end_wh: NDArray[np.float64]  # [T', N]
    served_users: NDArray[np.float64]  # [T']
    objective: float
    c31: list[tuple[int, int]] = field(default_factory=list)  # (hour, uav): battery < E_min at its end
    c32: list[int] = field(default_factory=list)  # hours below p_min service
    empty: list[tuple[int, int]] = field(default_factory=list)  # (hour, uav): battery runs empty
    grounded: list[tuple[int, int]] = field(default_factory=list)  # (first hour, uav): failed, cannot fly

    @property
    def breaks(self) -> bool:
        return bool(self.c31 or self.c32 or self.empty or self.grounded)

    def describe(self, scenario: Scenario) -> str:
        """One line: which constraint breaks first, and when (or that the rest of the day holds)."""
        parts = []
        if self.empty:
            h, i = min(self.empty)
            parts.append(f"uav{i}'s battery runs empty in hour {h}")
        if self.c31:
            h, i = min(self.c31)
            lv = int(self.schedule[h - self.start_hour, i])
            e = float(self.battery_end_wh[h - self.start_hour, i])
            need = float(physics.e_min(scenario, lv))
            more = f" (+{len(self.c31) - 1} more)" if len(self.c31) > 1 else ""
            parts.append(
                f"C3.1 breaks for uav{i} at the end of hour {h}: {e:.1f} Wh < E_min {need:.1f} Wh"
                f" ({physics.LEVEL_NAMES[lv]}){more}"
            )
        if self.c32:
            h = min(self.c32)
            more = f" (+{len(self.c32) - 1} more hours)" if len(self.c32) > 1 else ""
            parts.append(f"C3.2 breaks in hour {h}: service below p_min = {scenario.service.p_min:g}{more}")
        if self.grounded:
            h, i = min(self.grounded)
            parts.append(f"uav{i} is out (battery or link failed): it cannot fly its plan from hour {h}")
        return "; ".join(parts) if parts else "the rest of the day holds (C3.1, C3.2, no empty battery)"

    def to_dict(self) -> dict[str, Any]:
        return {
            "start_hour": self.start_hour,
            "objective": round(self.objective, 4),
            "served_users": round(float(self.served_users.sum()), 4),
            "c31_violations": [list(v) for v in self.c31],
            "c32_violations": list(self.c32),
            "empty_battery": [list(v) for v in self.empty],
            "grounded": [list(v) for v in self.grounded],
            "battery_end_wh": np.round(self.battery_end_wh[-1], 3).tolist()
            if len(self.battery_end_wh)
            else [],
        }


def forecast(
    scenario: Scenario,
    schedule: Any,
    served: Any,
    total: Any,
    start_hour: int,
    initial_wh: Any,
    initial_level: Any,
    capacity_wh: Any | None = None,
    failed: Any | None = None,
) -> Forecast:
    """Evaluate ``schedule`` [T', N] for hours ``start_hour``.. from batteries ``initial_wh`` at
    levels ``initial_level``; ``capacity_wh`` [N] per UAV (None: the scenario's); ``failed`` [N] bool:
    those UAVs stay on the ground (and count as ``grounded`` where the schedule flies them)."""
    sched = np.array(schedule, dtype=np.int64, copy=True)
    N = sched.shape[1]
    e0 = np.asarray(initial_wh, dtype=float).copy()
    lv0 = np.asarray(initial_level, dtype=np.int64).copy()
    cap0 = float(scenario.battery.capacity_wh)
    caps = np.full(N, cap0) if capacity_wh is None else np.asarray(capacity_wh, dtype=float)
    dead = np.zeros(N, bool) if failed is None else np.asarray(failed, dtype=bool)
    grounded = []
    for i in np.nonzero(dead)[0]:
        flies = np.nonzero(sched[:, i] != physics.GROUND)[0]
        if len(flies):
            grounded.append((start_hour + int(flies[0]), int(i)))
        sched[:, i] = physics.GROUND
        e0[i] = 0.0
        lv0[i] = physics.GROUND
    caps = np.minimum(caps, cap0)
    e0 = np.minimum(e0, caps)
    ev = evaluate(
        scenario,
        sched,
        served,
        total,
        start_hour=start_hour,
        initial_wh=e0,
        initial_level=lv0,
        capacity_wh=caps,
    )
    alive = ~dead
    return Forecast(
        start_hour=start_hour,
        schedule=sched,
        battery_end_wh=ev.battery_end_wh,
        served_users=ev.served_users,
        objective=ev.objective,
        c31=[(h, i) for h, i in ev.c31_violations if alive[i]],
        c32=list(ev.c32_violations),
        empty=[(h, i) for h, i in ev.empty_battery if alive[i]],
        grounded=sorted(grounded),
    )


def better(a: Forecast, b: Forecast) -> bool:
    """Is forecast ``a`` better than ``b``: safety first (fewer batteries run empty, then fewer C3.1
    breaks: a UAV that cannot climb back to charge), then fewer hours below the service floor (C3.2),
    then a higher objective."""

    def key(f: Forecast) -> tuple[int, int, int, float]:
        return (len(f.empty), len(f.c31), len(f.c32), -f.objective)

    return key(a) < key(b)
