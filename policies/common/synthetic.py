"""A synthetic P2 mapping with a chosen minimum-serving profile (tests, and until P2 ships).

Users served by m UAVs follow a saturating curve ``U (1 - q^m)`` rounded to whole users,
with q chosen per hour so that exactly ``k_t`` UAVs are the fewest meeting ``p_min``.
"""

from __future__ import annotations

import math

import numpy as np

from uav_twin.twin.model.evaluate import min_serving
from uav_twin.twin.model.mapping import ServiceMap

# The default day (paper Fig. 2b shape): fewest serving UAVs per hour for p_min = 0.85.
DEFAULT_MIN_SERVING: tuple[int, ...] = (
    0, 0, 0, 0, 0, 1, 2, 4, 4, 6, 6, 5, 5, 6, 6, 6, 6, 4, 4, 2, 2, 1, 0, 0,
)  # fmt: skip
USERS_PER_SERVING_UAV = 60  # users present per UAV of the minimum, hours with users


def synthetic_mapping(
    n_uavs: int,
    min_serving_profile: tuple[int, ...] | list[int] = DEFAULT_MIN_SERVING,
    *,
    p_min: float = 0.85,
    users_per_uav: int = USERS_PER_SERVING_UAV,
    radius_m: float = 600.0,
) -> ServiceMap:
    """A :class:`ServiceMap` for ``n_uavs`` (m = 0..n_uavs) meeting ``min_serving_profile``."""
    ks = [int(k) for k in min_serving_profile]
    T = len(ks)
    total = [users_per_uav * k + (15 if k else 0) for k in ks]
    served = []
    for t, k in enumerate(ks):
        u = total[t]
        if k == 0 or u == 0:
            served.append([0.0] * (n_uavs + 1))
            continue
        q = (1.0 - p_min) ** (1.0 / (k - 0.5))
        row = [float(min(u, math.floor(u * (1.0 - q**m) + 0.5))) for m in range(n_uavs + 1)]
        served.append(row)
    got = min_serving(np.asarray(served), np.asarray(total, float), p_min)
    for t, k in enumerate(ks):  # rounding can shift the threshold by one: pin it
        if k and k <= n_uavs and got[t] != k:
            need = p_min * total[t]
            for m in range(n_uavs + 1):
                if m < k:
                    served[t][m] = min(served[t][m], math.ceil(need) - 1.0)
                else:
                    served[t][m] = max(served[t][m], float(math.ceil(need)))
            for m in range(1, n_uavs + 1):
                served[t][m] = max(served[t][m], served[t][m - 1])
    waypoints = []
    for _t in range(T):
        hour = []
        for m in range(n_uavs + 1):
            ang = [2.0 * math.pi * j / max(m, 1) for j in range(m)]
            hour.append(
                tuple((1000.0 + radius_m * math.cos(a), 1000.0 + radius_m * math.sin(a)) for a in ang)
            )
        waypoints.append(tuple(hour))
    return ServiceMap(
        total_users=tuple(total),
        served_users=tuple(tuple(r) for r in served),
        waypoints=tuple(waypoints),
        meta={"method": "synthetic", "min_serving": ks, "p_min": p_min},
    )
