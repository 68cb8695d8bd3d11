"""Flying days on :class:`P3Batch`: the one loop every planner and learner runs a day with.

A *policy* here maps the batch's current state to levels per UAV ([B, N], UAV order) for the
hour ``batch.t``; :func:`fly` steps the batch with it to the end of the day and reports, per
row, the evaluator's objective of the hours flown, whether they keep C3.1 and C3.2, the levels
applied and the discounted, scaled reward.  Rows may join at different hours (``joins``): the
exact return of a policy from a set of mixed-hour states then costs at most T batched steps.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.p3.env import P3Batch, Repair, action_to_levels, state_from_obs

Policy: TypeAlias = Callable[[P3Batch], NDArray[np.int64]]
"""levels [B, N] per UAV (UAV order) for the batch's current state (hour ``batch.t``)."""

ActFn: TypeAlias = Callable[[NDArray[np.float32]], NDArray[np.floating]]
"""A trained actor: observations [B, 2N + 1] -> actions in [-1, 1] [B, N]."""


def greedy_base(problem: P3Problem, extra_serving: int = 0) -> Policy:
    """The greedy baseline (``extra_serving`` UAVs over each hour's floor) as a policy."""
    from uav_twin.policies.greedy import greedy_levels

    def base(b: P3Batch) -> NDArray[np.int64]:
        return greedy_levels(problem, b.t, b.prev, b.e, extra_serving=extra_serving)

    return base


def actor_base(act_fn: ActFn) -> Policy:
    """A trained actor as a policy: it acts in the agent's slots, the levels go back to UAV order."""

    def base(b: P3Batch) -> NDArray[np.int64]:
        return b.to_uav_order(action_to_levels(act_fn(b.obs())))

    return base


@dataclass(frozen=True)
class Flight:
    """What :func:`fly` flew, per row of the batch."""

    levels: NDArray[np.int64]  # [hours flown, B, N] applied levels per UAV (0 before a row joins)
    objective: NDArray[np.float64]  # [B] served users + C x (harvest - consumption) over those hours
    feasible: NDArray[np.bool_]  # [B] C3.1 and C3.2 kept in every hour flown
    ret: NDArray[np.float64]  # [B] sum of gamma^(t - join) x scale x reward
    shielded: NDArray[np.bool_]  # [hours flown, B] the planning shield changed the row's levels


def fly(
    batch: P3Batch,
    policy: Policy,
    *,
    joins: NDArray[np.int64] | None = None,
    gamma: float = 1.0,
    scale: float = 1.0,
) -> Flight:
    """Step ``batch`` with ``policy`` from its hour to the end of the day.

    ``joins`` [B]: the hour each row starts at (default: the batch's hour for all); before it a
    row is held out of the batch.  The batch ends at hour T holding every row's last state.
    """
    T, B = batch.problem.n_hours, batch.n_envs
    first = batch.t if joins is None else int(min(batch.t, joins.min(initial=T)))
    joins = np.full(B, first) if joins is None else np.asarray(joins)
    e, prev = batch.e.copy(), batch.prev.copy()
    levels = np.zeros((max(T - first, 0), B, batch.problem.n_uavs), dtype=np.int64)
    objective, ret = np.zeros(B), np.zeros(B)
    feasible = np.ones(B, dtype=bool)
    shielded = np.zeros(levels.shape[:2], dtype=bool)
    for tau in range(first, T):
        rows = np.flatnonzero(joins <= tau)
        batch.n_envs, batch.t, batch.e, batch.prev = len(rows), tau, e[rows], prev[rows]
        r, comps = batch.step_levels(policy(batch))
        objective[rows] += comps["objective"]
        feasible[rows] &= ~(comps["c31"] | comps["c32"])
        ret[rows] += gamma ** (tau - joins[rows]) * scale * r
        levels[tau - first, rows] = comps["levels"]
        shielded[tau - first, rows] = comps["shielded"]
        e[rows], prev[rows] = batch.e, batch.prev
    batch.n_envs, batch.t, batch.e, batch.prev = B, T, e, prev
    return Flight(levels, objective, feasible, ret, shielded)


def base_day(problem: P3Problem, base: Policy, repair: Repair, order: str) -> NDArray[np.int64]:
    """The applied levels [T, N] (UAV order) of the day ``base`` flies from the start."""
    return base_flight(problem, base, repair, order).levels[:, 0]


def base_flight(
    problem: P3Problem, base: Policy, repair: Repair, order: str, *, shield: bool = False
) -> Flight:
    """:func:`fly` of one day ``base`` flies from the start (``shield``: through the planning
    shield, :mod:`policies.p3.shield`)."""
    b = P3Batch(problem, 1, repair=repair, order=order, shield=shield)
    b.reset()
    return fly(b, base)


def policy_returns(
    problem: P3Problem,
    obs: NDArray[np.floating],
    act: ActFn,
    *,
    gamma: float,
    reward_scale: float,
    repair: Repair,
    order: str,
) -> NDArray[np.float64]:
    """Discounted, scaled return [B] of the actor ``act`` from each state in ``obs`` [B, 2N + 1]
    to the end of the day (0 for rows at hour T): all rows advance hour by hour together, a row
    joining at its own hour, so one call costs at most T actor forwards."""
    e, lv, t0 = state_from_obs(problem, obs)
    if len(t0) == 0 or t0.min() >= problem.n_hours:
        return np.zeros(len(t0))
    b = P3Batch(problem, len(t0), repair=repair, order=order)
    b.e, b.prev, b.t = e, lv, int(t0.min())
    return fly(b, actor_base(act), joins=t0, gamma=gamma, scale=reward_scale).ret
