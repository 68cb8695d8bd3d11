"""Calibrate ``users.per_hour`` to the authors' minimum-serving-UAV profile.

The authors' published code needs, hour by hour, this many serving UAVs for the 85 % service
rate (:data:`TARGET_MIN_SERVING`).  For each hour we find, with the default optimiser, the band
of user counts whose fewest serving UAVs is the target, keep its part where ``target - 1`` UAVs
fall short by RB capacity alone (so a better optimiser can never lower the minimum), and take
the middle (robust against optimiser changes in both directions).  Run
``python -m uav_twin.policies.p2.calibrate``; paste the printed tuple into ``twin/model/scenario.py``
(``_USERS_PER_HOUR``).
"""

from __future__ import annotations

import sys

import numpy as np

from uav_twin.policies.p2.mapping import hour_curve
from uav_twin.twin.model.evaluate import min_serving
from uav_twin.twin.model.scenario import Scenario

TARGET_MIN_SERVING: tuple[int, ...] = (
    0, 0, 0, 0, 0, 1, 2, 4, 4, 6, 6, 5, 5, 6, 6, 6, 6, 4, 4, 2, 2, 1, 0, 0,
)  # fmt: skip


def min_serving_for(s: Scenario, t: int, n: int, m_max: int) -> int:
    """Fewest serving UAVs reaching p_min for hour t with n users (m_max + 1 if none up to m_max)."""
    r = hour_curve(s, t, m_max, n_users=n)
    k = int(min_serving(np.asarray([r.served]), np.asarray([n]), s.service.p_min)[0])
    return m_max + 1 if k < 0 else k


def band(s: Scenario, t: int, target: int) -> tuple[int, int]:
    """(first, last) user count with min serving == target, by bisection on both edges.

    The search for the level-L edge is bounded by :func:`capacity_floor` (L), where L - 1 UAVs
    cannot reach p_min with every RB in use.
    """

    def f(n: int) -> int:
        return min_serving_for(s, t, n, target + 1)

    def first_reaching(level: int, a: int) -> int:
        b = capacity_floor(s, level)  # f(b) >= level for sure; f(a) < level assumed
        while b - a > 1:
            mid = (a + b) // 2
            if f(mid) >= level:
                b = mid
            else:
                a = mid
        return b

    start = first_reaching(target, 0) if target > 1 else 1
    end = first_reaching(target + 1, max(start, capacity_floor(s, target)) - 1) - 1
    return start, end


def capacity_floor(s: Scenario, target: int) -> int:
    """Fewest users that target - 1 UAVs cannot serve at p_min even with every RB used."""
    from uav_twin.twin.model.radio import RadioModel

    model = RadioModel.from_scenario(s)
    cap = model.rbs_per_uav // max(1, model.min_rbs)
    return int(np.floor(cap * (target - 1) / s.service.p_min)) + 1


def calibrate(s: Scenario | None = None, verbose: bool = True) -> tuple[int, ...]:
    s = s or Scenario()
    out = []
    for t, target in enumerate(TARGET_MIN_SERVING):
        if target == 0:
            out.append(0)
            continue
        a, b = band(s, t, target)
        # prefer counts where target - 1 UAVs fall short by RB capacity alone: a better optimiser
        # can then never lower the minimum (only geometry-limited counts could move)
        lo = max(a, capacity_floor(s, target)) if target > 1 else a
        n = (lo + b) // 2 if lo <= b else (a + b) // 2
        k = min_serving_for(s, t, n, target + 1)
        if verbose:
            print(
                f"hour {t:2d}: target {target}: band {a}..{b}, capacity floor {lo} -> {n} (check {k})",
                file=sys.stderr,
                flush=True,
            )
        out.append(n)
    return tuple(out)


if __name__ == "__main__":
    print(calibrate())
