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
(interference), the M-th UAV hovers where its disk holds no user (:func:`harmless_spot`), and
only if no such spot exists is the drop kept and reported in ``PlacementResult.notes``.
"""

from __future__ import annotations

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
    """The default optimiser's curve for m = 0..n_max serving UAVs (monotone in m)."""
    rng = np.random.default_rng(seed)
    users = np.asarray(users, dtype=float).reshape(-1, 2)
    U = len(users)
    res = PlacementResult(served=[0], positions=[np.zeros((0, 2))])
    P = np.zeros((0, 2))
    cap_per = model.rbs_per_uav // max(1, model.min_rbs)
    for m in range(1, n_max + 1):
        upper = min(U, m * cap_per)
        cand = add_candidates(users, P, model, rng, n_candidates)
        batch = np.concatenate([np.repeat(P[None], len(cand), axis=0), cand[:, None, :]], axis=1)
        n, sc = score_batch(users, batch, model)
        res.evaluations += len(batch)
        Pg = batch[int(np.argmax(sc))]
        if int(n.max()) < upper:
            mv = None
            if m > kmeans_upto:  # large fleets: move only the new UAV and its neighbours
                d = np.linalg.norm(Pg - Pg[-1], axis=1)
                mv = np.nonzero(d <= 2.0 * model.coverage_radius_m + step0_m)[0]
            Pg, ng, ev = local_search(
                users, Pg, model, step0_m=step0_m, step_min_m=step_min_m, target=upper, movable=mv
            )
            res.evaluations += ev
        else:
            ng = int(n.max())
        best_P, best_n = Pg, ng
        if m <= kmeans_upto and best_n < upper:
            starts = []
            n_starts = kmeans_starts if m <= kmeans_many_upto else 1
            for _ in range(n_starts):  # coarse search from each start, then refine the best
                Pk = kmeans_seed(users, m, model, rng)
                Pk, nk, ev = local_search(users, Pk, model, step0_m=step0_m, step_min_m=40.0, target=upper)
                res.evaluations += ev
                starts.append((nk, Pk))
            nk, Pk = max(starts, key=lambda x: x[0])
            Pk, nk, ev = local_search(users, Pk, model, step0_m=20.0, step_min_m=step_min_m, target=upper)
            res.evaluations += ev
            if nk > best_n:
                best_P, best_n = Pk, nk
        for _ in range(jumps):
            if best_n >= upper or m < 2 or m > kmeans_upto:
                break
            Pj, nj, ev = relocate(users, best_P, model, rng, n_candidates)
            res.evaluations += ev
            if nj <= best_n:
                break
            Pj, nj, ev = local_search(
                users, Pj, model, step0_m=step0_m / 2, step_min_m=step_min_m, target=upper
            )
            res.evaluations += ev
            best_P, best_n = Pj, nj
        if best_n < res.served[-1]:
            spot = harmless_spot(users, model)
            if spot is not None:  # the extra UAV hovers where its disk holds no user: no harm
                best_P, best_n = np.vstack([P, spot[None]]), res.served[-1]
            else:
                res.notes.append(f"m={m}: best found {best_n} < {res.served[-1]} with m-1 (interference)")
        P = best_P
        res.served.append(best_n)
        res.positions.append(P.copy())
    return res


def harmless_spot(users: NDArray, model: RadioModel, n_grid: int = 41) -> NDArray | None:
    """A point of the area whose coverage disk holds no user (farthest from them), or None."""
    h = model.half_area_m
    g = np.linspace(-h, h, n_grid)
    gx, gy = np.meshgrid(g, g)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    if len(users) == 0:
        return pts[0]
    d2 = ((pts[:, None, :] - users[None]) ** 2).sum(-1).min(axis=1)
    k = int(np.argmax(d2))
    return pts[k] if d2[k] > model.coverage_radius_m**2 else None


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
