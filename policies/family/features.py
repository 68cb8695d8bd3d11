"""The scenario-conditioned observation: the P3 state padded to the family's largest fleet, with
the scenario's normalised parameters beside it, every value in [0, 1].

Layout (``S`` = :attr:`Family.n_max` slots, ``T`` = 24 hours), :func:`obs_dim` values in all:

==============================  =====  ===========================================================
part                            size   value
==============================  =====  ===========================================================
batteries                       S      E_i / E_cap in the agent's slots (0 in an empty slot)
altitudes                       S      H_i / H_Chg (0 in an empty slot)
present                         S      1 for a UAV of this fleet, 0 for an empty slot
hour                            1      t / T
parameters                      8      capacity, mean start battery / capacity, weight, eta_c,
                                       panel area, p_min, C, N: each (x - min) / (max - min) over
                                       the family's range (0.5 where the family fixes it)
energy costs                    9      this hour's Wh to move from level a to b and hold there
                                       (the airframe's power terms), / E_cap, a, b in 0..2
harvest per hour                T      each hour's harvest at the charging level / E_cap
users per hour                  T      each hour's users / the day's most
floor per hour                  T      each hour's fewest serving UAVs meeting p_min / S
served-users curve, this hour   S + 1  users served by m = 0..S serving UAVs / this hour's users
this hour                       3      harvest / E_cap, fewest serving UAVs for 100 % / S,
                                       charging pays (0 or 1)
floor, this hour                S      1 in the slots j < this hour's fewest serving UAVs meeting
                                       p_min (a thermometer over the battery order), else 0
serving is safe                 S      1 where the slot's UAV can serve this hour and end it at or
                                       above what the repair calls safe (``policies.p3.env.
                                       safe_end_wh``: E_min of the level, enough to land next
                                       hour), else 0 (and 0 in an empty slot)
==============================  =====  ===========================================================
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.policies.family.spec import PARAMS, Family, base_value
from uav_twin.policies.p3.env import safe_end_wh, state_from_obs
from uav_twin.twin.model.physics import CHARGE, SERVE

N_PARAMS = len(PARAMS)
HOURS = 24


def obs_dim(n_max: int, n_hours: int = HOURS) -> int:
    """Length of the conditioned observation for ``n_max`` slots and an ``n_hours`` day."""
    return 5 * n_max + 1 + N_PARAMS + 9 + 3 * n_hours + (n_max + 1) + 3


def present_flags(obs: NDArray[np.floating], n_max: int) -> NDArray[np.floating]:
    """[B, n_max]: the presence flags of conditioned observations ``obs`` [B, obs_dim]."""
    return np.asarray(obs)[:, 2 * n_max : 3 * n_max]


def scenario_params(family: Family, problem: P3Problem) -> NDArray[np.float64]:
    """[8] the problem's parameters of :data:`PARAMS`, each normalised over the family's range."""
    s = problem.scenario
    out = np.empty(N_PARAMS)
    for k, name in enumerate(PARAMS):
        v = float(problem.initial_wh.mean() / s.battery.capacity_wh) if name == "start_share" else None
        v = base_value(s, name) if v is None else v
        lo, hi = family.range(name)
        out[k] = 0.5 if hi - lo <= 0 else (v - lo) / (hi - lo)
    return out


class Conditioner:
    """The conditioned observation of one problem: :meth:`__call__` maps the plain P3 state
    ``[B, 2N + 1]`` (``policies.p3.env.observe``, in the agent's slots) to ``[B, obs_dim]``."""

    def __init__(self, family: Family, problem: P3Problem):
        S, N, T = family.n_max, problem.n_uavs, problem.n_hours
        if N > S:
            raise ValueError(f"fleet of {N} UAVs: the family's actor has {S} slots")
        self.S, self.N, self.T = S, N, T
        tab = problem.table
        cap = float(tab.capacity_wh)
        total = np.asarray(problem.total, dtype=float)
        served = np.zeros((T, S + 1))
        served[:, : N + 1] = problem.served
        served[:, N + 1 :] = problem.served[:, -1:]
        curve = served / np.maximum(total, 1e-9)[:, None]
        curve[total <= 0] = 1.0
        harvest = tab.harvest_wh[:, CHARGE, CHARGE] / cap
        day = np.concatenate(
            [
                scenario_params(family, problem),
                np.zeros(9),  # this hour's energy costs: filled per hour
                harvest,
                total / max(float(total.max()), 1e-9),
                np.maximum(problem.min_serving, 0) / S,
            ]
        )
        hourly = np.concatenate(
            [
                tab.used_wh.reshape(T, 9) / cap,
                curve,
                harvest[:, None],
                (np.where(problem.full_serving < 0, S, problem.full_serving) / S)[:, None],
                np.asarray(problem.pays, dtype=float)[:, None],
                np.arange(S)[None, :] < problem.min_serving[:, None],
            ],
            axis=1,
        )
        self._day = day
        self._hourly = np.vstack([hourly, hourly[-1:]])  # hour T (after the day): the last hour's
        self._present = np.zeros(S)
        self._present[:N] = 1.0
        self._problem = problem

    def __call__(self, plain: NDArray[np.floating]) -> NDArray[np.float32]:
        N, S, T = self.N, self.S, self.T
        plain = np.asarray(plain, dtype=np.float64).reshape(-1, 2 * N + 1)
        B = plain.shape[0]
        t = np.clip(np.rint(plain[:, 2 * N] * T).astype(np.int64), 0, T)
        e = np.zeros((B, S))
        h = np.zeros((B, S))
        e[:, :N] = plain[:, :N]
        h[:, :N] = plain[:, N : 2 * N]
        hr = self._hourly[t]
        day = np.broadcast_to(self._day, (B, self._day.size)).copy()
        day[:, N_PARAMS : N_PARAMS + 9] = hr[:, :9]
        safe = np.zeros((B, S))
        safe[:, :N] = self._serve_safe(plain, t)
        obs = np.concatenate(
            [e, h, np.broadcast_to(self._present, (B, S)), plain[:, 2 * N : 2 * N + 1], day, hr[:, 9:], safe],
            axis=1,
        )
        return np.clip(obs, 0.0, 1.0).astype(np.float32)

    def _serve_safe(self, plain: NDArray[np.float64], t: NDArray[np.int64]) -> NDArray[np.float64]:
        """[B, N] 1 where serving hour ``t`` from the plain state's battery and level ends the hour
        at or above :func:`~uav_twin.policies.p3.env.safe_end_wh` and never below empty (0 after
        the day)."""
        T, tab = self.T, self._problem.table
        e, prev, _ = state_from_obs(self._problem, plain)
        th = np.minimum(t, T - 1)[:, None]
        e_end, _, _, low = tab.step(th, prev, SERVE, e)
        ok = (e_end >= safe_end_wh(tab, th, SERVE, T) - 1e-9) & (low >= -1e-9) & (t[:, None] < T)
        return ok.astype(float)


def conditioned_act_fn(
    act: Callable[[NDArray[np.float32]], NDArray[np.floating]], family: Family, problem: P3Problem
) -> Callable[[NDArray[np.float32]], NDArray[np.float64]]:
    """A conditioned actor (``[B, obs_dim] -> [B, S]``) as the plain ActFn of ``problem``
    (``[B, 2N + 1] -> [B, N]``): its first N slots act, the empty slots' actions are dropped."""
    cond = Conditioner(family, problem)

    def plain_act(obs: NDArray[np.float32]) -> NDArray[np.float64]:
        return np.asarray(act(cond(obs)), dtype=np.float64)[:, : cond.N]

    return plain_act
