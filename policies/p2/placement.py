"""Serving-UAV placement for one hour: the default optimiser, k-means and random baselines.

Every placement is scored by the one association, :func:`twin.model.radio.associate` (batched).

Default optimiser (``greedy``), for M = 1..N in turn so the curve is monotone by construction:

1. *greedy add*: the M-th UAV goes to the best of a batch of candidates (unserved users and
   the centroids of the unserved users around them, plus a coarse grid), the first M-1 staying
   where they were for M-1;
2. *local search*: steepest-ascent pattern search on the exact served count (tie-broken by
   fewer RBs in use, which pulls overlapping disks apart) over all UAVs, 8 directions, step
   halving from ``step0_m`` to ``step_min_m``;
3. for M <= ``kmeans_upto`` more starts from capacity-aware k-means (clusters capped at one
   UAV's RB capacity; ``kmeans_starts`` of them up to ``kmeans_many_upto``, else one), each
   searched coarsely, the best refined, and the better of both kept; then up to ``jumps``
   single-UAV jumps (:func:`relocate`) each followed by a local search;
4. for M > ``kmeans_upto`` only the new UAV and its neighbours are searched (speed).

Served counts are never below the (M-1) result in practice because step 1 keeps the old UAVs
and the local search only accepts improvements; should every position of the new UAV still hurt
(interference), the M-th UAV hovers where its disk holds no user (:func:`grow_curve`, the loop
over M that :func:`policies.p2.city.city_curve` shares, with :func:`quiet_spots`), and only if no
such spot exists is the drop kept and reported in ``PlacementResult.notes``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from uav_twin.twin.model.radio import RadioModel, associate

_DIRS = np.array(
    [
        [1, 0],
        [-1, 0],
        [0, 1],
        [0, -1],
        [0.7071, 0.7071],
        [-0.7071, 0.7071],
        [0.7071, -0.7071],
        [-0.7071, -0.7071],
    ]
)


@dataclass
class PlacementResult:
    """One hour's curve: ``served[m]`` users with ``positions[m]`` ([m, 2]) for m = 0..n_max."""

    served: list[int]
    positions: list[NDArray[np.float64]]
    evaluations: int = 0
    notes: list[str] = field(default_factory=list)


def score_batch(users: NDArray, P: NDArray, model: RadioModel) -> tuple[NDArray, NDArray]:
    """(served [B], tie-break score [B]) of a batch of placements [B, M, 2]."""
    a = associate(users, P, model)
    served = a.served.astype(float)
    used = a.rbs_used.sum(axis=1) / max(1.0, model.rbs_per_uav * P.shape[1])
    return a.served, served - 1e-3 * used


def _clip(P: NDArray, model: RadioModel) -> NDArray:
    h = model.half_area_m
    return np.clip(P, -h, h)


def local_search(
    users: NDArray,
    P: NDArray,
    model: RadioModel,
    *,
    step0_m: float = 160.0,
    step_min_m: float = 20.0,
    max_iter: int = 60,
    target: int | None = None,
    movable: NDArray | None = None,
) -> tuple[NDArray, int, int]:
    """Pattern search from placement ``P`` [M, 2]; returns (placement, served, evaluations).

    ``movable`` (indices) restricts the search to some UAVs, the others stay put.
    """
    P = _clip(np.asarray(P, dtype=float).copy(), model)
    M = P.shape[0]
    served, score = score_batch(users, P[None], model)
    best_n, best_s = int(served[0]), float(score[0])
    evals = 1
    if M == 0:
        return P, best_n, evals
    step = step0_m
    it = 0
    while step >= step_min_m and it < max_iter:
        if target is not None and best_n >= target:
            break
        it += 1
        mv = np.arange(M) if movable is None else np.asarray(movable)
        cand = np.repeat(P[None], len(mv) * len(_DIRS), axis=0)
        idx = np.repeat(mv, len(_DIRS))
        cand[np.arange(len(cand)), idx] += step * np.tile(_DIRS, (len(mv), 1))
        cand = _clip(cand, model)
        n, sc = score_batch(users, cand, model)
        evals += len(cand)
        k = int(np.argmax(sc))
        if sc[k] > best_s + 1e-9:
            P, best_n, best_s = cand[k], int(n[k]), float(sc[k])
        else:
            step *= 0.5
    return P, best_n, evals


def kmeans_seed(
    users: NDArray, M: int, model: RadioModel, rng: np.random.Generator, iters: int = 12
) -> NDArray:
    """Capacity-aware k-means: M centres; users beyond one UAV's capacity spill to their next centre."""
    U = len(users)
    if U == 0:
        return rng.uniform(-model.half_area_m, model.half_area_m, size=(M, 2))
    cap = model.rbs_per_uav / max(1, model.min_rbs)
    # k-means++ initialisation
    C = [users[rng.integers(U)]]
    for _ in range(1, M):
        d2 = np.min(((users[:, None, :] - np.asarray(C)[None]) ** 2).sum(-1), axis=1)
        p = d2 / d2.sum() if d2.sum() > 0 else None
        C.append(users[rng.choice(U, p=p)])
    C = np.asarray(C, dtype=float)
    for _ in range(iters):
        d2 = ((users[:, None, :] - C[None]) ** 2).sum(-1)  # [U, M]
        order = np.argsort(d2, axis=1)
        assign = np.full(U, -1)
        load = np.zeros(M)
        # capacity-aware: users nearest their centre first take their first choice, else the next
        for u in np.argsort(d2.min(axis=1)):
            for c in order[u]:
                if load[c] < cap and d2[u, c] <= model.coverage_radius_m**2 * 4:
                    assign[u] = c
                    load[c] += 1
                    break
        newC = C.copy()
        for c in range(M):
            sel = assign == c
            if sel.any():
                newC[c] = users[sel].mean(axis=0)
        if np.allclose(newC, C):
            break
        C = newC
    return _clip(C, model)


def add_candidates(
    users: NDArray, P: NDArray, model: RadioModel, rng: np.random.Generator, k: int
) -> NDArray:
    """Candidate positions [K, 2] for one more UAV given placement P."""
    a = associate(users, P, model) if len(P) else None
    unserved = users if a is None else users[a.uav < 0]
    cands = []
    if len(unserved):
        pick = unserved[rng.choice(len(unserved), size=min(k, len(unserved)), replace=False)]
        cands.append(pick)
        # one mean-shift step: centroid of the unserved users within the coverage radius
        d2 = ((pick[:, None, :] - unserved[None]) ** 2).sum(-1)
        w = d2 <= model.coverage_radius_m**2
        cands.append((w @ unserved) / np.maximum(w.sum(1, keepdims=True), 1))
    h = model.half_area_m
    g = np.linspace(-h, h, 5)
    gx, gy = np.meshgrid(g, g)
    cands.append(np.column_stack([gx.ravel(), gy.ravel()]))
    return _clip(np.vstack(cands), model)


def grow_curve(
    users: NDArray,
    n_max: int,
    model: RadioModel,
    add_one: Callable[[int, NDArray], tuple[NDArray | None, int, int]],
) -> PlacementResult:
    """The curve for m = 0..n_max serving UAVs, each m grown from m - 1's placement [m - 1, 2].

    ``add_one(m, P)`` gives (m UAVs' placement [m, 2] or None for none worth flying, its served
    count, the placements it scored).  Where that serves fewer users than m - 1, m - 1's placement
    plus one UAV at the next of :func:`quiet_spots` is kept instead (a UAV whose coverage disk holds
    no user serves, and interferes with, nobody: the curve does not fall); should even that fall
    short, the drop is reported in ``PlacementResult.notes``.
    """
    users = np.asarray(users, dtype=float).reshape(-1, 2)
    res = PlacementResult(served=[0], positions=[np.zeros((0, 2))])
    P, spares, used = np.zeros((0, 2)), None, 0
    for m in range(1, n_max + 1):
        Pn, n, evals = add_one(m, P)
        res.evaluations += evals
        if Pn is None or n < res.served[-1]:
            spares = quiet_spots(users, model, n_max) if spares is None else spares
            Pn, used = np.vstack([P, spares[used % len(spares)][None]]), used + 1
            n = int(associate(users, Pn, model).served)
            if n < res.served[-1]:
                res.notes.append(f"m={m}: best found {n} < {res.served[-1]} with m-1 (interference)")
        P = Pn
        res.served.append(n)
        res.positions.append(P.copy())
    return res


def greedy_curve(
    users: NDArray,
    n_max: int,
    model: RadioModel,
    *,
    seed: int = 0,
    n_candidates: int = 32,
    kmeans_upto: int = 8,
    kmeans_starts: int = 4,
    kmeans_many_upto: int = 6,
    jumps: int = 2,
    step0_m: float = 160.0,
    step_min_m: float = 10.0,
) -> PlacementResult:
    """The default optimiser's curve for m = 0..n_max serving UAVs (monotone in m, see the module doc)."""
    rng = np.random.default_rng(seed)
    users = np.asarray(users, dtype=float).reshape(-1, 2)
    cap_per = model.rbs_per_uav // max(1, model.min_rbs)

    def add_one(m: int, P: NDArray) -> tuple[NDArray, int, int]:
        upper = min(len(users), m * cap_per)
        cand = add_candidates(users, P, model, rng, n_candidates)
        batch = np.concatenate([np.repeat(P[None], len(cand), axis=0), cand[:, None, :]], axis=1)
        n, sc = score_batch(users, batch, model)
        evals = len(batch)
        best_P, best_n = batch[int(np.argmax(sc))], int(n.max())
        if best_n < upper:
            mv = None
            if m > kmeans_upto:  # large fleets: move only the new UAV and its neighbours
                d = np.linalg.norm(best_P - best_P[-1], axis=1)
                mv = np.nonzero(d <= 2.0 * model.coverage_radius_m + step0_m)[0]
            best_P, best_n, ev = local_search(
                users, best_P, model, step0_m=step0_m, step_min_m=step_min_m, target=upper, movable=mv
            )
            evals += ev
        if m <= kmeans_upto and best_n < upper:
            starts = []
            for _ in range(kmeans_starts if m <= kmeans_many_upto else 1):
                Pk = kmeans_seed(users, m, model, rng)  # coarse search from each start, refine the best
                Pk, nk, ev = local_search(users, Pk, model, step0_m=step0_m, step_min_m=40.0, target=upper)
                evals += ev
                starts.append((nk, Pk))
            nk, Pk = max(starts, key=lambda x: x[0])
            Pk, nk, ev = local_search(users, Pk, model, step0_m=20.0, step_min_m=step_min_m, target=upper)
            evals += ev
            if nk > best_n:
                best_P, best_n = Pk, nk
        for _ in range(jumps if 2 <= m <= kmeans_upto else 0):
            if best_n >= upper:
                break
            Pj, nj, ev = relocate(users, best_P, model, rng, n_candidates)
            evals += ev
            if nj <= best_n:
                break
            best_P, best_n, ev = local_search(
                users, Pj, model, step0_m=step0_m / 2, step_min_m=step_min_m, target=upper
            )
            evals += ev
        return best_P, best_n, evals

    return grow_curve(users, n_max, model, add_one)


def quiet_spots(users: NDArray, model: RadioModel, n: int, n_grid: int = 61) -> NDArray[np.float64]:
    """``n`` hover points [n, 2] for UAVs that cannot help: first where the coverage disk holds no
    user (such a UAV covers, and so interferes with, nobody), two radii apart where the area allows,
    then the least crowded."""
    h = model.half_area_m
    g = np.linspace(-h, h, n_grid)
    pts = np.column_stack([a.ravel() for a in np.meshgrid(g, g)])
    load = _users_within(pts, users, model.coverage_radius_m)
    order = np.argsort(load, kind="stable")
    taken = np.zeros(len(pts), dtype=bool)
    out: list[int] = []
    for sep, most in ((2.0 * model.coverage_radius_m, 0.0), (0.0, 0.0), (0.0, np.inf)):
        for j in order:
            if len(out) == n or load[j] > most:
                break
            if taken[j] or any(((pts[j] - pts[o]) ** 2).sum() < sep**2 - 1e-9 for o in out):
                continue
            taken[j] = True
            out.append(int(j))
    out += [int(order[k % len(pts)]) for k in range(n - len(out))]  # more UAVs than grid points
    return pts[np.asarray(out, dtype=np.int64)].reshape(n, 2)


def _users_within(pts: NDArray, users: NDArray, radius_m: float, chunk: int = 512) -> NDArray[np.float64]:
    """How many of ``users`` [U, 2] lie within ``radius_m`` of each of ``pts`` [K, 2] (m): [K]."""
    users = np.asarray(users, dtype=float).reshape(-1, 2)
    out = np.zeros(len(pts))
    for a in range(0, len(pts), chunk):
        d2 = ((pts[a : a + chunk, None, :] - users[None]) ** 2).sum(-1)
        out[a : a + chunk] = (d2 <= radius_m**2).sum(axis=1)
    return out


def relocate(
    users: NDArray, P: NDArray, model: RadioModel, rng: np.random.Generator, k: int
) -> tuple[NDArray, int, int]:
    """Best single jump: one UAV moved to one candidate position (unserved users' centroids)."""
    M = len(P)
    cand = add_candidates(users, P, model, rng, k)
    batch = np.repeat(P[None], M * len(cand), axis=0)
    batch[np.arange(len(batch)), np.repeat(np.arange(M), len(cand))] = np.tile(cand, (M, 1))
    n, sc = score_batch(users, batch, model)
    j = int(np.argmax(sc))
    return batch[j], int(n[j]), len(batch)


def random_placement(
    users: NDArray, m: int, model: RadioModel, rng: np.random.Generator
) -> tuple[NDArray, int]:
    """A uniformly random placement of m UAVs over the area and its served count."""
    h = model.half_area_m
    P = rng.uniform(-h, h, size=(m, 2))
    return P, int(associate(users, P, model).served)


def upper_bound(users: NDArray, m: int, model: RadioModel) -> int:
    """Users inside any possible coverage, capped by the total RB capacity of m UAVs."""
    users = np.asarray(users, dtype=float).reshape(-1, 2)
    h = model.half_area_m
    coverable = int((np.abs(users) <= h + model.coverage_radius_m).all(axis=1).sum())
    return min(coverable, m * (model.rbs_per_uav // max(1, model.min_rbs)))


def multistart(
    users: NDArray,
    m: int,
    model: RadioModel,
    *,
    starts: int = 12,
    seed: int = 0,
    init: NDArray | None = None,
) -> tuple[NDArray, int]:
    """A slow reference: local search (to 5 m) from k-means and random starts (and ``init``)."""
    rng = np.random.default_rng(seed)
    users = np.asarray(users, dtype=float).reshape(-1, 2)
    h = model.half_area_m
    seeds = [] if init is None else [np.asarray(init, dtype=float)]
    for k in range(starts):
        seeds.append(kmeans_seed(users, m, model, rng) if k % 2 == 0 else rng.uniform(-h, h, size=(m, 2)))
    best_P, best_n = np.zeros((m, 2)), -1
    for P0 in seeds:
        P, n, _ = local_search(users, P0, model, step0_m=240.0, step_min_m=5.0, max_iter=200)
        if n > best_n:
            best_P, best_n = P, n
    return best_P, best_n
