"""Fortified rollout (Bertsekas, *Reinforcement Learning and Optimal Control*, 2019, Sec. 2.4):
one-step lookahead over joint moves, a base policy finishing the day, on the exact hourly table.

P3's day is deterministic and its hourly model is known (``twin.model.physics.TransitionTable``), so
any base policy can be improved by *rollout*: in each hour, try a set of joint actions, finish
the day from each with the base policy, and apply the best.  Three heuristics finish every
candidate (the *superheuristic* variant: the best of several bases) -- the base policy itself,
greedy, and "follow the incumbent", the best day found so far.  The incumbent makes the rollout
*fortified*: it only leaves the incumbent's day where a candidate day is strictly better, so a
pass never ends worse than it started.  Passes repeat from hour 0 until one gains nothing.

Joint moves (:func:`joint_moves`), in the battery-ranked slots of ``order="battery"`` (the UAVs
are identical, so "the j-th fullest" is the meaningful name of a UAV):

* ``single``: one UAV to one of its two other levels (2N);
* ``pair``: two UAVs each to another level (4 x N(N-1)/2);
* ``block``: the k >= 3 fullest or the k emptiest UAVs at one level all to another level (the
  coordinated moves single flips cannot make, e.g. several UAVs climbing to charge at once).

Every candidate passes through the env's feasibility repair (``repair="floor"``), and every day
is scored by the evaluator's objective (served users + C x (harvest - consumption)); a day that
breaks C3.1 or C3.2 in any hour is never chosen.  Cost: about (2N + 4 N^2 / 2 + blocks) x 3
heuristics x the hours left, batched env steps per hour; 3-7 s for N = 15-17 on one core.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.p3.day import Flight, Policy, base_day, fly, greedy_base
from uav_twin.policies.p3.env import P3Batch

MOVES = ("single", "pair", "block")
_TOL = 1e-6

BasePolicy: TypeAlias = Policy
"""levels [B, N] per UAV (UAV order) for the batch's current state (hour ``batch.t``)."""


def joint_moves(center: NDArray[np.int64], moves: Sequence[str] = MOVES) -> NDArray[np.int64]:
    """The candidate joint actions [K, N] around ``center`` [N] (agent slots), ``center`` first,
    duplicates removed."""
    bad = sorted(set(moves) - set(MOVES))
    if bad:
        raise ValueError(f"moves must be among {MOVES}, got {bad}")
    c0 = np.asarray(center, dtype=np.int64)
    N = c0.shape[0]
    out = [c0[None]]
    other = [[a for a in range(3) if a != c0[j]] for j in range(N)]
    if "single" in moves:
        for j in range(N):
            for a in other[j]:
                c = c0.copy()
                c[j] = a
                out.append(c[None])
    if "pair" in moves:
        for j, k in itertools.combinations(range(N), 2):
            for a, b in itertools.product(other[j], other[k]):
                c = c0.copy()
                c[j], c[k] = a, b
                out.append(c[None])
    if "block" in moves:
        for a in range(3):
            idx = np.flatnonzero(c0 == a)
            for b in range(3):
                if b == a:
                    continue
                for k in range(3, idx.size + 1):
                    for sel in (idx[:k], idx[-k:]):
                        c = c0.copy()
                        c[sel] = b
                        out.append(c[None])
    cand = np.concatenate(out)
    _, first = np.unique(cand, axis=0, return_index=True)
    keep = np.sort(first)  # the centre (row 0) stays first
    return cand[keep]


def sample_move(center: NDArray[np.int64], rng: np.random.Generator) -> NDArray[np.int64]:
    """One joint move [N] away from ``center`` [N] (agent slots), drawn as :func:`joint_moves`
    lists them but without enumerating: a kind (single, pair or, where one exists, block) with
    equal odds, then one move of that kind uniformly."""
    c = np.asarray(center, dtype=np.int64).copy()
    N = c.shape[0]
    counts = np.bincount(c, minlength=3)
    kinds = ["single", "pair"] if N >= 2 else ["single"]
    if counts.max() >= 3:
        kinds.append("block")
    kind = kinds[int(rng.integers(len(kinds)))]
    if kind == "block":
        a = int(rng.choice(np.flatnonzero(counts >= 3)))
        idx = np.flatnonzero(c == a)
        k = int(rng.integers(3, idx.size + 1))
        sel = idx[:k] if rng.random() < 0.5 else idx[-k:]
        c[sel] = (a + int(rng.integers(1, 3))) % 3
        return c
    sel = rng.choice(N, size=1 if kind == "single" else 2, replace=False)
    c[sel] = (c[sel] + rng.integers(1, 3, size=sel.size)) % 3
    return c


@dataclass(frozen=True)
class RolloutResult:
    """The improved day and how it was found."""

    schedule: NDArray[np.int64]  # [T, N] applied levels per UAV
    objective: float  # the evaluator's objective of ``schedule``
    base_objective: float  # the base policy's own day (-inf if it breaks a constraint)
    history: list[float] = field(default_factory=list)  # objective after each pass
    candidates: float = 0.0  # mean joint actions tried per hour
    wall_s: float = 0.0

    @property
    def feasible(self) -> bool:
        """A day that keeps C3.1 and C3.2 in every hour was found."""
        return bool(self.history) and bool(np.isfinite(self.history[-1]))

    def info(self) -> dict[str, Any]:
        """JSON-ready figures (None for a day that breaks a constraint)."""
        return {
            "base_objective": finite_or_none(self.base_objective),
            "passes": len(self.history),
            "pass_objectives": [finite_or_none(v) for v in self.history],
            "candidates_per_hour": round(self.candidates, 1),
            "rollout_s": round(self.wall_s, 3),
        }


def finite_or_none(v: float, digits: int = 4) -> float | None:
    """``v`` rounded, or None where it is -inf (no feasible day): plan files hold strict JSON."""
    return round(float(v), digits) if np.isfinite(v) else None


def _finish(problem: P3Problem, w: P3Batch, how: str, base: BasePolicy, inc: NDArray[np.int64]) -> Flight:
    """Fly ``w`` to the end of the day with heuristic ``how`` (base, greedy or the incumbent)."""
    if how == "base":
        return fly(w, base)
    if how == "greedy":
        return fly(w, greedy_base(problem))
    return fly(w, lambda b: np.broadcast_to(inc[b.t], b.e.shape))  # the incumbent's levels per UAV


def _one_pass(
    problem: P3Problem,
    base: BasePolicy,
    inc: NDArray[np.int64],
    inc_val: float,
    *,
    repair: str,
    order: str,
    moves: Sequence[str],
    heuristics: Sequence[str],
) -> tuple[NDArray[np.int64], float, float]:
    """One fortified pass over the day from the incumbent ``inc`` (objective ``inc_val``)."""
    T, N = problem.n_hours, problem.n_uavs
    b = P3Batch(problem, 1, repair=repair, order=order)
    b.reset()
    sched = np.zeros((T, N), dtype=np.int64)
    past, n_cand = 0.0, 0
    for t in range(T):
        slots = b.slots()[0]
        center = base(b)[0][slots]  # agent slots
        cand = np.concatenate([inc[t][slots][None], joint_moves(center, moves)])
        B = cand.shape[0]
        n_cand += B
        w0 = P3Batch(problem, B, repair=repair, order=order)  # every candidate's hour t, once
        w0.t, w0.e, w0.prev = t, np.repeat(b.e, B, axis=0), np.repeat(b.prev, B, axis=0)
        _, c0 = w0.step_agent_levels(cand)
        v_now = np.where(c0["c31"] | c0["c32"], -np.inf, c0["objective"])
        best_v, best_lv = -np.inf, None
        for how in heuristics:  # each finishes the day from the same hour t + 1 states
            w = P3Batch(problem, B, repair=repair, order=order)
            w.t, w.e, w.prev = w0.t, w0.e.copy(), w0.prev.copy()
            rest = _finish(problem, w, how, base, inc)
            v = np.where(rest.feasible, v_now + rest.objective, -np.inf)
            i = int(np.argmax(v))
            if v[i] > best_v + _TOL:
                best_v = float(v[i])
                best_lv = np.concatenate([c0["levels"][i][None], rest.levels[:, i]])
        if best_lv is not None and past + best_v > inc_val + _TOL:  # a strictly better day
            inc = np.concatenate([sched[:t], best_lv])
            inc_val = past + best_v
        _, comps = b.step_levels(inc[t][None])
        sched[t] = comps["levels"][0]
        past += float(comps["objective"][0])
    return sched, past, n_cand / T


def rollout_schedule(
    problem: P3Problem,
    *,
    base: BasePolicy | None = None,
    passes: int = 6,
    moves: Sequence[str] = MOVES,
    repair: str = "floor",
    order: str = "battery",
    progress: Callable[[int, float], None] | None = None,
) -> RolloutResult:
    """Improve ``base`` (default: greedy) by fortified rollout; at most ``passes`` passes, stopping
    after the first pass that gains nothing.  ``progress(pass, objective)`` after each pass.

    Heuristics finishing each candidate: the base and the incumbent, plus greedy where the base
    is not greedy's default.  The result is never worse than the base policy's own day (where
    that day is feasible); where no feasible day is found, it is the base's day (objective -inf
    in ``history``) and the evaluator reports its violations.
    """
    if passes < 1:
        raise ValueError(f"passes must be >= 1, got {passes}")
    t0 = time.perf_counter()
    base_fn = base or greedy_base(problem)
    heuristics = ("base", "incumbent") if base is None else ("base", "greedy", "incumbent")
    best = base_day(problem, base_fn, repair, order)
    ev = problem.evaluate(best)
    base_obj = float(ev.objective) if ev.feasible else -np.inf
    best_val = base_obj
    history: list[float] = []
    cands = []
    for k in range(passes):
        sched, val, nc = _one_pass(
            problem, base_fn, best, best_val, repair=repair, order=order, moves=moves, heuristics=heuristics
        )
        cands.append(nc)
        ev = problem.evaluate(sched)
        val = float(ev.objective) if ev.feasible else -np.inf
        gained = val > best_val + _TOL
        if gained:
            best, best_val = sched, val
        history.append(best_val)
        if progress is not None:
            progress(k + 1, best_val)
        if not gained:
            break
    return RolloutResult(
        schedule=best,
        objective=float(problem.evaluate(best).objective),
        base_objective=base_obj,
        history=history,
        candidates=float(np.mean(cands)),
        wall_s=time.perf_counter() - t0,
    )


GREEDY_STARTS = (0, 1, 2)  # greedy bases (extra servers over the floor) the rollout planner starts from


def best_of_greedy_starts(
    problem: P3Problem,
    starts: Sequence[int] = GREEDY_STARTS,
    *,
    passes: int = 6,
    progress: Callable[[int, int, float], None] | None = None,
) -> tuple[int, list[RolloutResult]]:
    """:func:`rollout_schedule` from each greedy base with ``starts[k]`` extra servers over the floor;
    returns (index of the best feasible run, every run).  ``progress(start, pass, objective)``."""
    runs = []
    for x in starts:
        tell = None if progress is None else (lambda k, v, x=x: progress(x, k, v))
        base = None if x == 0 else greedy_base(problem, x)
        runs.append(rollout_schedule(problem, base=base, passes=passes, progress=tell))
    return int(np.argmax([r.objective if r.feasible else -np.inf for r in runs])), runs
