"""P2 over a city: the default optimiser's greedy add and local search, each step scored on the
users and UAVs around it only.

A UAV is heard only inside its coverage disk (``radio.coverage_radius_m`` = r): it serves, and
interferes with, only the users within r of it.  Adding a UAV at c, or moving the UAVs near c,
therefore changes the association only around c, and on an area many radii across
(:func:`is_city`) each step of :func:`placement.greedy_curve` is scored on a *window*:

* the UAVs within ``WINDOW_UAV_R`` radii of c (those that may share a user with a UAV near c),
* the users within r of any of them (everyone those UAVs may serve) and those around c,

with :func:`twin.model.radio.associate` (the one association, batched over candidate placements).  For
m = 1..N in turn (the first m - 1 stay where they were but for the new UAV's neighbours):

1. the m-th UAV goes to the candidate (unserved users and the centroids of the unserved users
   around them, plus a coarse grid) of the largest windowed gain; where none serves one more
   user, it hovers where its disk holds no user (:func:`placement.quiet_spots`) and step 2 is
   skipped;
2. it and the UAVs within 2 r + ``step0_m`` of it take a pattern search on their window;
3. the placement is scored by the exact association over *all* users and UAVs: that count is the
   mapping's.  Should it fall below m - 1's (a window misses a chain of spill-overs), the m - 1
   placement plus one UAV where its disk holds no user is kept: the curve never falls (the loop
   over m is :func:`placement.grow_curve`, the default optimiser's).

Cost per m: a few ms per windowed batch and one exact association (about 25 ms for 6400 users and
150 UAVs), so an hour's curve for m = 0..150 takes tens of seconds and the hours run in parallel
(:func:`policies.p2.mapping.compute_mapping`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.p2.placement import (
    PlacementResult,
    add_candidates,
    grow_curve,
    local_search,
    score_batch,
)
from uav_twin.twin.model.radio import RadioModel, associate

CITY_RADII = 12.0  # an area this many coverage radii across or more is a city
WINDOW_UAV_R = 3.0  # window UAVs: within this many coverage radii of the step's centre


def is_city(model: RadioModel) -> bool:
    """True where the area is :data:`CITY_RADII` coverage radii across or more (paper: 5)."""
    return model.area_m >= CITY_RADII * model.coverage_radius_m


def _window(users: NDArray, P: NDArray, centre: NDArray, reach_m: float, r: float) -> tuple[NDArray, NDArray]:
    """(indices of the UAVs within ``reach_m`` of ``centre``, indices of the users within r of any
    of them or within max(r, ``reach_m`` - 2 r) + r of the centre), r the coverage radius, m."""
    near = np.flatnonzero(((P - centre) ** 2).sum(axis=1) <= reach_m**2) if len(P) else np.zeros(0, int)
    anchors = np.vstack([P[near], centre[None]])
    d2 = ((users[:, None, :] - anchors[None]) ** 2).sum(-1)
    core = max(r, reach_m - 2.0 * r)
    mine = (d2[:, :-1] <= r * r).any(axis=1) | (d2[:, -1] <= (core + r) ** 2)
    return near, np.flatnonzero(mine)


def _best_addition(users: NDArray, P: NDArray, model: RadioModel, cands: NDArray) -> tuple[NDArray, float]:
    """(the candidate [2] of the largest windowed gain, that gain in users; tie-break: fewer RBs)."""
    r = model.coverage_radius_m
    best, best_gain = cands[0], -np.inf
    for c in cands:
        near, mine = _window(users, P, c, WINDOW_UAV_R * r, r)
        if mine.size == 0:
            continue
        _, s0 = score_batch(users[mine], P[near][None], model)
        _, s1 = score_batch(users[mine], np.vstack([P[near], c[None]])[None], model)
        gain = float(s1[0] - s0[0])
        if gain > best_gain + 1e-9:
            best, best_gain = c, gain
    return best, best_gain


def _refine(users: NDArray, P: NDArray, model: RadioModel, step0_m: float, step_min_m: float) -> NDArray:
    """Pattern search of the last UAV of ``P`` and its neighbours on their window."""
    r = model.coverage_radius_m
    c = P[-1]
    movable = np.flatnonzero(((P - c) ** 2).sum(axis=1) <= (2.0 * r + step0_m) ** 2)
    near, mine = _window(users, P, c, 2.0 * r + step0_m + WINDOW_UAV_R * r, r)
    if mine.size == 0:
        return P
    mv = np.searchsorted(near, movable)  # the movable are within the window's reach: all in `near`
    Pw, _, _ = local_search(users[mine], P[near], model, step0_m=step0_m, step_min_m=step_min_m, movable=mv)
    out = P.copy()
    out[near] = Pw
    return out


def city_curve(
    users: NDArray,
    n_max: int,
    model: RadioModel,
    *,
    seed: int = 0,
    n_candidates: int = 32,
    step0_m: float = 160.0,
    step_min_m: float = 10.0,
) -> PlacementResult:
    """The hour's curve for m = 0..n_max serving UAVs over a city (see the module doc)."""
    rng = np.random.default_rng(seed)
    users = np.asarray(users, dtype=float).reshape(-1, 2)

    def add_one(m: int, P: NDArray) -> tuple[NDArray | None, int, int]:
        cands = add_candidates(users, P, model, rng, n_candidates)
        c, gain = _best_addition(users, P, model, cands)
        if gain < 0.5:  # no candidate serves one more user
            return None, -1, len(cands) + 1
        Pn = _refine(users, np.vstack([P, c[None]]), model, step0_m, step_min_m)
        return Pn, int(associate(users, Pn, model).served), len(cands) + 1

    return grow_curve(users, n_max, model, add_one)
