"""Critic diagnostics for a trained P3 agent (either learner): is its Q right where the decisions are made?

Along the greedy day (the baseline every repaired plan starts from), for each hour with a service
floor, compare the critic's Q with the true discounted, scaled return of (that hour's action, then
greedy to the end of the day), for the greedy action and for "greedy plus one extra server" (the
move by which the exact optimum beats greedy).  An advantage critic (``critic_target="rollout-adv"``)
is read as Q = V + A, with V its actor's exact return.  A critic that is to lead the actor past greedy must
get the sign of that advantage right.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.greedy import greedy_levels
from uav_twin.policies.p3.day import fly, greedy_base
from uav_twin.policies.p3.env import P3Batch, level_to_action
from uav_twin.twin.model.physics import SERVE


@dataclass(frozen=True)
class CalibrationRow:
    hour: int
    true_value: float  # discounted scaled return of greedy from this hour
    q_value: float  # the critic's Q(s, greedy action)
    true_adv: float  # true return change of one extra server this hour (greedy after)
    q_adv: float  # the critic's Q change for the same action change


def _greedy_return(b: P3Batch, first_agent: np.ndarray, gamma: float, scale: float) -> float:
    """Discounted, scaled return of ``first_agent`` (agent slots) this hour, then greedy."""
    t0, greedy = b.t, greedy_base(b.problem)

    def policy(x: P3Batch) -> np.ndarray:
        return x.to_uav_order(first_agent) if x.t == t0 else greedy(x)

    return float(fly(b, policy, gamma=gamma, scale=scale).ret[0])


def _actor_value(
    problem: P3Problem, model: Any, obs: np.ndarray, repair: str, order: str, scale: float
) -> float:
    """The model's actor's exact return from ``obs`` [1, 2N + 1] (the V of an advantage critic)."""
    from uav_twin.policies.mbpi.agent import actor_returns

    g = actor_returns(
        problem, model.actor, obs, gamma=float(model.gamma), reward_scale=scale, repair=repair, order=order
    )
    return float(g[0])


@dataclass(frozen=True)
class ExtraServerPoint:
    """One hour of the greedy day where one more UAV could serve, with the true returns."""

    hour: int
    obs: np.ndarray  # [2N + 1] the agent's state
    greedy: np.ndarray  # [N] greedy's levels in the agent's slots
    extra: np.ndarray  # [N] the same plus one more server (the fullest non-server)
    v_greedy: float  # discounted scaled return of greedy from this hour
    v_extra: float  # the same after the extra server this hour (greedy after)


def extra_server_points(
    problem: P3Problem,
    *,
    repair: str = "floor",
    order: str = "index",
    gamma: float,
    reward_scale: float = 0.01,
) -> list[ExtraServerPoint]:
    """The hours with a floor > 0 along the greedy day and the true value of one extra server."""
    b = P3Batch(problem, 1, repair=repair, order=order)
    b.reset()
    out: list[ExtraServerPoint] = []
    for t in range(problem.n_hours):
        g_uav = greedy_levels(problem, t, b.prev[0], b.e[0])[None]
        g_ag = np.take_along_axis(g_uav, b.slots(), axis=1)
        free = np.flatnonzero(g_ag[0] != SERVE)
        if problem.min_serving[t] > 0 and free.size:
            alt = g_ag.copy()
            alt[0, free[0]] = SERVE
            v_g = _greedy_return(copy.deepcopy(b), g_ag, gamma, reward_scale)
            v_a = _greedy_return(copy.deepcopy(b), alt, gamma, reward_scale)
            out.append(ExtraServerPoint(t, b.obs()[0], g_ag[0], alt[0], v_g, v_a))
        b.step_levels(g_uav)
    return out


def critic_calibration(
    problem: P3Problem, model: Any, *, repair: str = "floor", order: str = "index", reward_scale: float = 0.01
) -> list[CalibrationRow]:
    """Rows for the hours with a floor > 0 (``model``: a trained agent of either learner)."""
    import torch as th

    gamma = float(model.gamma)
    rows: list[CalibrationRow] = []
    model.critic.set_training_mode(False)
    for pt in extra_server_points(
        problem, repair=repair, order=order, gamma=gamma, reward_scale=reward_scale
    ):
        obs = np.repeat(pt.obs[None], 2, axis=0)
        act = level_to_action(np.stack([pt.greedy, pt.extra]))
        with th.no_grad():
            q = model.critic.q1_forward(th.as_tensor(obs), th.as_tensor(act)).numpy()[:, 0]
        if getattr(model.config, "critic_target", "td") == "rollout-adv":  # an advantage critic: + V
            q = q + _actor_value(problem, model, obs[:1], repair, order, reward_scale)
        rows.append(
            CalibrationRow(pt.hour, pt.v_greedy, float(q[0]), pt.v_extra - pt.v_greedy, float(q[1] - q[0]))
        )
    return rows


def summarise(rows: list[CalibrationRow]) -> dict[str, float]:
    """mean |Q - V| / mean |V|, the share of hours where the advantage's sign is right, mean
    |advantage error| and mean |true advantage| (scaled reward units)."""
    if not rows:
        return dict.fromkeys(("q_rel_err", "adv_sign_ok", "adv_abs_err", "true_adv_mean"), float("nan"))
    tv = np.array([r.true_value for r in rows])
    qv = np.array([r.q_value for r in rows])
    ta = np.array([r.true_adv for r in rows])
    qa = np.array([r.q_adv for r in rows])
    return {
        "q_rel_err": float(np.mean(np.abs(qv - tv)) / max(float(np.mean(np.abs(tv))), 1e-9)),
        "adv_sign_ok": float(np.mean(np.sign(ta) == np.sign(qa))),
        "adv_abs_err": float(np.mean(np.abs(qa - ta))),
        "true_adv_mean": float(np.mean(np.abs(ta))),
    }
