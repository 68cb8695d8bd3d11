"""Ground users of each hour (paper Sec. II-A), seeded and reproducible.

In hour ``t`` there are ``users.per_hour[t]`` users; ``ceil(n / users.users_per_hotspot)``
hotspot centres are drawn uniformly in the area shrunk by ``users.hotspot_margin_m``, each at
least ``users.hotspot_min_sep_m`` from the earlier ones (a hard-core process: hotspots are
distinct places; after 200 misses a centre is kept anyway); a share
``users.hotspot_share`` of the users sits around the centres (isotropic Gaussian of std
``users.hotspot_sigma_m``, centres picked uniformly), the rest is uniform over the area.  Users
are clipped to the area.  Each hour has its own random streams, seeded by
``(users.seed, t)``, so an hour's users do not depend on the other hours, and the first k
hotspot centres of an hour do not depend on how many there are.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from uav_twin.twin.model.errors import ScenarioError
from uav_twin.twin.model.scenario import Scenario


def check_p2(s: Scenario) -> None:
    """Raise ScenarioError (one line) for P2 parameters that are each valid but clash."""
    half = 0.5 * s.radio.area_m
    if s.users.hotspot_margin_m >= half:
        raise ScenarioError(
            f"users.hotspot_margin_m: must be < half of radio.area_m ({half:g} m), "
            f"got {s.users.hotspot_margin_m:g}"
        )
    from uav_twin.twin.model.radio import check_radio

    check_radio(s)


def n_hotspots(s: Scenario, n_users: int) -> int:
    """Hotspot centres in an hour with ``n_users`` users."""
    return 0 if n_users <= 0 else math.ceil(n_users / s.users.users_per_hotspot)


def hotspot_centres(s: Scenario, t: int, n_users: int | None = None) -> NDArray[np.float64]:
    """Hotspot centres [K, 2] of hour ``t`` (metres east/north of the origin)."""
    n = s.users.per_hour[t] if n_users is None else n_users
    k = n_hotspots(s, n)
    half = 0.5 * s.radio.area_m - s.users.hotspot_margin_m
    rng = np.random.default_rng([s.users.seed, t, 1])
    sep2 = s.users.hotspot_min_sep_m**2
    out: list[NDArray[np.float64]] = []
    while len(out) < k:  # sequential hard-core draw: the first k centres do not depend on the count
        for _ in range(_TRIES):
            c = rng.uniform(-half, half, size=2)
            if all(float(((c - o) ** 2).sum()) >= sep2 for o in out):
                break
        out.append(c)  # after _TRIES misses the last draw is kept (the area is too full)
    return np.asarray(out, dtype=float).reshape(k, 2)


_TRIES = 200


def hour_users(s: Scenario, t: int, n_users: int | None = None) -> NDArray[np.float64]:
    """Users [U, 2] of hour ``t``; ``n_users`` overrides ``users.per_hour[t]`` (calibration)."""
    if not 0 <= t < len(s.users.per_hour):
        raise ScenarioError(f"hour {t}: outside 0..{len(s.users.per_hour) - 1}")
    n = int(s.users.per_hour[t] if n_users is None else n_users)
    if n <= 0:
        return np.zeros((0, 2))
    half = 0.5 * s.radio.area_m
    centres = hotspot_centres(s, t, n)
    rng = np.random.default_rng([s.users.seed, t, 2])
    n_hot = round(s.users.hotspot_share * n) if len(centres) else 0
    which = rng.integers(0, len(centres), size=n_hot) if n_hot else np.zeros(0, dtype=int)
    hot = centres[which] + rng.normal(0.0, s.users.hotspot_sigma_m, size=(n_hot, 2))
    uni = rng.uniform(-half, half, size=(n - n_hot, 2))
    return np.clip(np.vstack([hot, uni]), -half, half)
