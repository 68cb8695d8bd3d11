"""Re-planning the rest of a day from a measured state (``uav-twin run --replan [exact|actor]``).

Two re-planners of the executor's kind (:data:`twin.model.forecast.Replanner`), each with candidates
from the measured (level, battery) of each UAV, scored by :func:`twin.model.forecast.forecast`
(per-UAV capacity, failed UAVs grounded); the better candidate is returned:

* :func:`replan_rest_of_day` (``--replan exact``): the exact planner from that state and the greedy
  hourly rule from the same state (the exact solve: 20 ms to 2 s for the rest of a 17-UAV day, 20 s
  at most);
* :class:`ActorReplanner` (``--replan actor``): a trained actor's decisions from that state, hour by
  hour, and the same greedy rule (the actor's decisions: 4-8 ms, one forward pass per hour).
"""

from __future__ import annotations

import contextlib

import numpy as np

from uav_twin.policies.common.problem import P3Problem, problem_from_tables
from uav_twin.policies.exact import solve_exact
from uav_twin.policies.greedy.greedy import greedy_levels
from uav_twin.twin.model.forecast import better, forecast
from uav_twin.twin.model.physics import GROUND


def replan_rest_of_day(
    scenario, served, total, start_hour, initial_wh, initial_level, capacity_wh=None, failed=None
):
    """The remaining hours ``start_hour .. T-1`` from the measured (level, battery) of each UAV (the
    executor's :data:`twin.model.forecast.Replanner`; missions/ never imports policies/).

    Two candidates, scored by :func:`twin.model.forecast.forecast` (per-UAV capacity, failed UAVs grounded):
    the exact planner from that state (policies.exact, one flow source per UAV state; failed UAVs left
    out; it assumes the scenario's capacity for every battery) and the greedy hourly rule run from the
    same state with each battery clipped at what it holds now.  The better one is returned."""
    served = np.asarray(served, dtype=float)
    total = np.asarray(total, dtype=float)
    N = served.shape[1] - 1
    dead = np.zeros(N, bool) if failed is None else np.asarray(failed, bool)
    cands = []
    with contextlib.suppress(Exception):  # no exact plan (infeasible from here, solver limit): greedy only
        cands.append(_exact_tail(scenario, served, total, start_hour, initial_wh, initial_level, dead))
    cands.append(
        _greedy_tail(scenario, served, total, start_hour, initial_wh, initial_level, capacity_wh, dead)
    )
    return _best(cands, scenario, served, total, start_hour, initial_wh, initial_level, capacity_wh, dead)


def _best(cands, scenario, served, total, start_hour, initial_wh, initial_level, capacity_wh, dead):
    """The candidate (levels [T - start_hour, N], None: none) the forecast scores best."""
    best = None
    for sched in cands:
        if sched is None:
            continue
        fc = forecast(
            scenario, sched, served, total, start_hour, initial_wh, initial_level, capacity_wh, dead
        )
        if best is None or better(fc, best[1]):
            best = (sched, fc)
    return best[0]


def _exact_tail(scenario, served, total, start_hour, initial_wh, initial_level, dead):
    N = served.shape[1] - 1
    alive = np.nonzero(~dead)[0]
    if not len(alive):
        return None
    sc = scenario.override(**{"fleet.n_uavs": len(alive)}) if len(alive) != N else scenario
    prob = problem_from_tables(sc, served[:, : len(alive) + 1], total)
    res = solve_exact(
        prob,
        bin_wh=2.0,
        time_limit=20.0,
        start_hour=int(start_hour),
        initial_wh=np.asarray(initial_wh, dtype=float)[alive],
        initial_level=np.asarray(initial_level, dtype=np.int64)[alive],
    )
    if res.schedule is None:
        return None
    out = np.full((served.shape[0] - start_hour, N), GROUND, dtype=np.int64)
    out[:, alive] = res.schedule
    return out


def _greedy_tail(scenario, served, total, start_hour, initial_wh, initial_level, capacity_wh, dead):
    prob = problem_from_tables(scenario, served, total)
    T, N = served.shape[0], served.shape[1] - 1
    e = np.asarray(initial_wh, dtype=float).copy()
    prev = np.asarray(initial_level, dtype=np.int64).copy()
    cap = np.full(N, scenario.battery.capacity_wh) if capacity_wh is None else np.asarray(capacity_wh, float)
    out = np.zeros((T - start_hour, N), dtype=np.int64)
    for k, t in enumerate(range(start_hour, T)):
        act = greedy_levels(prob, t, prev, e)
        act[dead] = GROUND
        out[k] = act
        e, _, _, _ = prob.table.step(t, prev, act, e)
        e = np.minimum(e, cap)
        prev = act
    return out


class ActorReplanner:
    """``--replan actor``: the rest of the day decided by a trained actor from the measured state.

    ``problem``: the plan's day (the actor's fit is checked on it once, here: a one-line
    :class:`UavTwinError` where the model was trained for another scenario or fleet); ``model_dir``:
    the model folder (:func:`shipped_model` picks the shipped one that fits).  Each call flies the
    actor from ``start_hour`` with the measured batteries and levels (a failed UAV seen with an
    empty battery and kept on the ground), through the floor repair, and returns it or the greedy
    rule's day from the same state, whichever :func:`twin.model.forecast.forecast` scores better."""

    def __init__(self, problem: P3Problem, model_dir):
        from uav_twin.policies.actor.plan import planning_actor

        self.problem, self.model_dir = problem, model_dir
        self.act, meta = planning_actor(problem, model_dir)
        self.order = meta.config.order

    def actor_tail(self, start_hour: int, initial_wh, initial_level, dead) -> np.ndarray:
        """The actor's levels [T - start_hour, N] from the state at ``start_hour`` (``initial_wh`` [N]
        Wh, ``initial_level`` [N] the levels flown in the hour before, ``dead`` [N] failed UAVs)."""
        from uav_twin.policies.p3.day import actor_base, fly
        from uav_twin.policies.p3.env import P3Batch

        dead = np.asarray(dead, bool)
        b = P3Batch(self.problem, 1, repair="floor", order=self.order)
        b.reset()
        b.t = int(start_hour)
        b.e = np.where(dead, 0.0, np.asarray(initial_wh, dtype=float))[None, :]
        b.prev = np.where(dead, GROUND, np.asarray(initial_level, dtype=np.int64))[None, :]
        base = actor_base(self.act)

        def policy(batch: P3Batch) -> np.ndarray:
            lv = base(batch)
            lv[:, dead] = GROUND
            return lv

        return fly(b, policy).levels[:, 0]

    def __call__(
        self, scenario, served, total, start_hour, initial_wh, initial_level, capacity_wh=None, failed=None
    ):
        N = np.asarray(served).shape[1] - 1
        dead = np.zeros(N, bool) if failed is None else np.asarray(failed, bool)
        cands = [
            self.actor_tail(start_hour, initial_wh, initial_level, dead),
            _greedy_tail(scenario, served, total, start_hour, initial_wh, initial_level, capacity_wh, dead),
        ]
        return _best(cands, scenario, served, total, start_hour, initial_wh, initial_level, capacity_wh, dead)


def shipped_model(problem: P3Problem):
    """The shipped actor that plans ``problem``: the default model (the paper's scenario), else the
    shipped generalist (a member of its family); a one-line :class:`UavTwinError` naming both and
    ``--replan-model`` where neither does."""
    from uav_twin.policies.actor.model import load_meta
    from uav_twin.policies.actor.plan import check_fits
    from uav_twin.policies.planners import DEFAULT_DDPG_MODEL, FAMILY_DDPG_MODEL
    from uav_twin.twin.model.errors import UavTwinError

    why = []
    for d in (DEFAULT_DDPG_MODEL, FAMILY_DDPG_MODEL):
        try:
            check_fits(problem, load_meta(d), d.name)
        except UavTwinError as err:
            why.append(str(err).split(";")[0])
            continue
        return d
    raise UavTwinError(
        f"--replan actor: no shipped model plans this scenario ({'; '.join(why)}); train one with "
        "'uav-twin train' and give it with --replan-model DIR"
    )
