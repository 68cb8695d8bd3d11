"""Small synthetic plans for tests and demos."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uav_twin.missions.plan import Plan


# --------------------------------------------------------------------------- demo plans
def demo_plan(
    schedule: Any,
    *,
    spread_m: float = 150.0,
    users: int = 100,
    date: str | None = None,
    **scenario_fields: Any,
) -> Plan:
    """A small synthetic plan (tests, demos): ``schedule`` [T][N], P2 waypoints within ``spread_m``
    of the homes, ``users`` per hour served in proportion to the serving UAVs."""
    from uav_twin.missions.plan import make_plan
    from uav_twin.twin.model.mapping import ServiceMap
    from uav_twin.twin.model.scenario import Scenario

    sched = np.asarray(schedule, dtype=np.int64)
    T, N = sched.shape
    fields: dict[str, Any] = {"fleet.n_uavs": N, "fleet.n_hours": T, "users.per_hour": (users,) * T}
    if date:
        fields["site.date"] = date
    fields.update(scenario_fields)
    sc = Scenario().override(**fields)
    served = [
        [min(float(users), users * m / max(1, N) * 1.2) if m else 0.0 for m in range(N + 1)] for _ in range(T)
    ]
    wps = []
    for t in range(T):
        hour = []
        for m in range(N + 1):
            ang = [2 * math.pi * (k + 0.37 * t) / max(m, 1) for k in range(m)]
            hour.append(
                tuple(
                    (round(spread_m * math.cos(a) + 10.0 * k, 3), round(spread_m * math.sin(a), 3))
                    for k, a in enumerate(ang)
                )
            )
        wps.append(tuple(hour))
    mapping = ServiceMap(
        total_users=(users,) * T, served_users=tuple(map(tuple, served)), waypoints=tuple(wps)
    )
    return make_plan(sc, mapping, sched, generator={"policy": "demo"})
