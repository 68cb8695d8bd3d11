"""The whole P2 mapping: for every hour t and every m = 0..N, served users and waypoints."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from uav_twin.policies.p2.city import city_curve, is_city
from uav_twin.policies.p2.placement import PlacementResult, greedy_curve, quiet_spots, random_placement
from uav_twin.policies.p2.users import check_p2, hour_users
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.mapping import ServiceMap
from uav_twin.twin.model.radio import RadioModel, associate
from uav_twin.twin.model.scenario import Scenario

METHODS = ("greedy", "ddpg", "best", "random")


def hour_curve(
    s: Scenario,
    t: int,
    n_max: int,
    method: str = "greedy",
    *,
    ddpg_steps: int = 2000,
    n_users: int | None = None,
) -> PlacementResult:
    """One hour's curve with ``method`` (see :data:`METHODS`)."""
    model = RadioModel.from_scenario(s)
    users = hour_users(s, t, n_users)
    seed = int(s.users.seed) * 100 + t
    if len(users) == 0:
        return PlacementResult(
            served=[0] * (n_max + 1), positions=[_park(m, model) for m in range(n_max + 1)]
        )
    if method == "greedy":
        if is_city(model):  # each step scored on the users and UAVs around it
            return city_curve(users, n_max, model, seed=seed)
        return greedy_curve(users, n_max, model, seed=seed)
    if method == "random":
        rng = np.random.default_rng(seed)
        out = PlacementResult(served=[0], positions=[np.zeros((0, 2))])
        for m in range(1, n_max + 1):
            P, n = random_placement(users, m, model, rng)
            out.served.append(n)
            out.positions.append(P)
        return out
    if method in ("ddpg", "best"):
        from uav_twin.policies.p2.ddpg import ddpg_curve

        d = ddpg_curve(users, n_max, model, steps=ddpg_steps, seed=seed)
        if method == "ddpg":
            return d
        g = greedy_curve(users, n_max, model, seed=seed)
        for m in range(1, n_max + 1):
            if d.served[m] > g.served[m]:
                g.served[m], g.positions[m] = d.served[m], d.positions[m]
                g.notes.append(f"m={m}: DDPG placement serves more")
            if g.served[m] < g.served[m - 1]:  # keep the curve monotone: m-1's placement + a quiet UAV
                P = np.vstack([g.positions[m - 1], quiet_spots(users, model, 1)])
                n = int(associate(users, P, model).served)
                if n > g.served[m]:
                    g.served[m], g.positions[m] = n, P
        return g
    raise UavTwinError(f"unknown P2 method '{method}' (choose one of: {', '.join(METHODS)})")


def _park(m: int, model: RadioModel) -> np.ndarray:
    """Waypoints for hours without users: a row along the area's centre line."""
    if m == 0:
        return np.zeros((0, 2))
    xs = np.linspace(-0.5, 0.5, m + 2)[1:-1] * model.area_m if m > 1 else np.zeros(1)
    return np.column_stack([xs, np.zeros(m)])


def default_workers(s: Scenario) -> int:
    """Worker processes for the hours: every core on a city (:func:`policies.p2.city.is_city`), else 1."""
    import os

    return (os.cpu_count() or 1) if is_city(RadioModel.from_scenario(s)) else 1


def _hour_row(s: Scenario, t: int, N: int, method: str, ddpg_steps: int, busy: bool) -> tuple:
    """(users present, served [N + 1], waypoints, notes) of hour ``t`` (``busy`` False: no users)."""
    if not busy:
        r = hour_curve(s.override(**{"users.per_hour": (0,) * s.fleet.n_hours}), t, N)
        n_tot = 0
    else:
        r = hour_curve(s, t, N, method, ddpg_steps=ddpg_steps)
        n_tot = int(s.users.per_hour[t])
    served = tuple(float(v) for v in r.served)
    wps = tuple(tuple((round(float(x), 2), round(float(y), 2)) for x, y in P) for P in r.positions)
    return n_tot, served, wps, [f"hour {t}: {n}" for n in r.notes]


def compute_mapping(
    s: Scenario,
    *,
    n_uavs: int | None = None,
    method: str = "greedy",
    ddpg_steps: int = 2000,
    hours: list[int] | None = None,
    progress: Callable[[int], None] | None = None,
    workers: int = 1,
) -> ServiceMap:
    """The mapping ``served_users[t][m]`` for m = 0..N (N = ``n_uavs`` or ``fleet.n_uavs``);
    ``workers`` > 1: the hours as parallel tasks in that many processes."""
    check_p2(s)
    if method not in METHODS:
        raise UavTwinError(f"unknown P2 method '{method}' (choose one of: {', '.join(METHODS)})")
    N = int(s.fleet.n_uavs if n_uavs is None else n_uavs)
    if N < 1:
        raise UavTwinError(f"--uavs: need at least 1 UAV, got {N}")
    if workers < 1:
        raise UavTwinError(f"--workers: expected at least 1 process, got {workers}")
    T = s.fleet.n_hours
    t0 = time.perf_counter()
    args = [(s, t, N, method, ddpg_steps, hours is None or t in hours) for t in range(T)]
    if workers == 1:
        rows = []
        for a in args:
            rows.append(_hour_row(*a))
            if progress:
                progress(1)
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(min(workers, T)) as pool:
            jobs = {pool.submit(_hour_row, *a): a[1] for a in args}
            done = {}
            for f in as_completed(jobs):
                done[jobs[f]] = f.result()
                if progress:
                    progress(1)
        rows = [done[t] for t in range(T)]
    total, served, wps, notes = (list(x) for x in zip(*rows, strict=True))
    meta = {
        "method": method,
        "seed": int(s.users.seed),
        "n_uavs": N,
        "compute_s": round(time.perf_counter() - t0, 3),
        "area_m": s.radio.area_m,
        "city": is_city(RadioModel.from_scenario(s)),
        "frame": "metres east/north of the site origin; area centred on it",
        "notes": [n for hour in notes for n in hour],
    }
    if method in ("ddpg", "best"):
        meta["ddpg_steps"] = ddpg_steps
    return ServiceMap(total_users=tuple(total), served_users=tuple(served), waypoints=tuple(wps), meta=meta)
