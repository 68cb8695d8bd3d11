"""P3 as a Markov decision process, exactly as the seed paper's Sec. IV-B.

* State (2N + 1 values, normalised to [0, 1]): each UAV's battery at the start of hour t
  over capacity, E_res_i / E_cap; each UAV's altitude H_i / H_Chg (0, H_Srv / H_Chg or 1);
  and the hour t / T.
* Action: one value per UAV in [-1, 1]; the env maps it to the paper's relaxed range
  (-0.5, 2.5) as ``1 + 1.5 x`` and rounds to the nearest level of {0 ground, 1 serve,
  2 charge}: x < -1/3 -> 0, -1/3 <= x < 1/3 -> 1, x >= 1/3 -> 2.
* Transitions: only :meth:`twin.model.physics.TransitionTable.step` (exact hourly battery).
* Reward r = r1 + r2 + r3 (``scenario.reward``):
  r1 = p_C1 if any UAV breaks C3.1 (end of hour below E_min(a), or an empty battery
  within the hour) plus p_C2 if C3.2 (service rate >= p_min) is broken;
  r2 = users served by the hour's serving UAVs (P2 mapping), 0 when more UAVs serve than
  the fewest that reach 100 % service (no reward for over-provisioning);
  r3 = c1 x (UAVs on the ground) in hours where landing beats charging, c2 x (UAVs
  charging) in hours where charging pays (``twin.model.physics.charging_pays``: harvest > hold
  power, from the physics), plus ``energy_weight`` x C x (harvest - consumption) (0 in the
  paper; our refinement that aligns the reward with the true objective).
* ``order="battery"`` (a stated choice, not the paper's fixed indexing): the N UAVs are
  listed fullest first in the state and action slot j acts for the j-th fullest UAV.  The
  UAVs are identical, so this is the same MDP with the permutation symmetry factored out
  (the state holds the same 2N + 1 values); the policy then learns "the k fullest serve"
  once instead of once per UAV index.  ``"index"`` (default) is the paper's fixed order.
* ``start="random"`` (not the paper): each day starts with each UAV's battery drawn uniformly
  in 10-100 % of capacity instead of the problem's start batteries, so that one actor plans from
  any start (a steady-state day's, :mod:`policies.common.steady`).
* A problem with an end target (``P3Problem.end_target_wh``, a steady-state day's start) also
  flags C3.1 in the last hour where the day ends in the air or its sorted batteries do not
  dominate the target (:func:`twin.model.evaluate.misses_end_target`), as the evaluator judges it.
* 24 hourly steps; an episode always runs the whole horizon (violations are penalised,
  never terminate), so a batch of environments stays in lockstep.

``repair="floor"`` (off by default, *not* the paper: see :func:`repair_levels`) replaces
dominated or unsafe actions and promotes the fullest UAVs to serving until the hour's floor
is met.  ``repair="promote"`` (also not the paper) further promotes UAVs to serving beyond
the floor while the marginal users served beat the energy given up (``C`` x the Wh), decided
from the mapping and the physics, where the greedy baseline can still finish the day
feasibly; ``"promote-rollout"`` also where a greedy rollout of the rest of the day says it
pays.  See :func:`repair_levels` step 4.
"""

from __future__ import annotations

import typing
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.problem import P3Problem
from uav_twin.twin.model.evaluate import hour_objective, misses_end_target
from uav_twin.twin.model.physics import CHARGE, GROUND, SERVE, TransitionTable

_TOL = 1e-9
#: the env's repair of the agent's levels (not the paper; see :func:`repair_levels`)
Repair = Literal["none", "floor", "promote", "promote-rollout"]
REPAIR_MODES: tuple[Repair, ...] = ("none", "floor", "promote", "promote-rollout")
#: whether the repair also promotes UAVs to serving beyond the floor, and by which rule
Promote = Literal["none", "marginal", "rollout"]
ORDERS = ("index", "battery")
#: where each day starts: the problem's start batteries, or drawn per day and UAV (a model for any start)
START_BATTERIES = ("fixed", "random")
RANDOM_START = (0.1, 1.0)  # share of capacity a random start battery is drawn from, uniformly
RELAXED_HALF_RANGE = 1.5  # [-1, 1] -> (-0.5, 2.5): relaxed = 1 + 1.5 x


def check_order(order: str) -> str:
    """Validate a UAV ordering name (see :class:`P3Batch`)."""
    if order not in ORDERS:
        raise ValueError(f"order must be one of {ORDERS}, got {order!r}")
    return order


def rank_uavs(e: NDArray, prev: NDArray) -> NDArray[np.int64]:
    """[.., N] permutation listing the UAVs fullest first (ties: higher level first, then index).

    ``perm[.., j]`` is the UAV the agent sees (and acts for) in slot j under ``order="battery"``.
    """
    e = np.asarray(e, dtype=np.float64)
    key = -np.round(e, 9) * 4.0 - np.asarray(prev)  # levels are 0..2: breaks exact battery ties only
    return np.argsort(key, axis=-1, kind="stable")


def repair_mode(repair: str) -> Repair:
    """``repair`` checked: one of :data:`REPAIR_MODES`."""
    if repair not in REPAIR_MODES:
        raise ValueError(f"repair must be one of {REPAIR_MODES}, got {repair!r}")
    return typing.cast(Repair, repair)


def apply_repair(
    problem: P3Problem, mode: Repair, t: int, prev: NDArray, e: NDArray, levels: NDArray
) -> NDArray[np.int64]:
    """The levels the env applies in hour ``t`` under repair ``mode`` (a name of REPAIR_MODES):
    ``levels`` unchanged for 'none', else :func:`repair_levels` with that mode's promotion."""
    if mode == "none":
        return np.asarray(levels, dtype=np.int64)
    promote: Promote = {"promote": "marginal", "promote-rollout": "rollout"}.get(mode, "none")  # type: ignore[assignment]
    return repair_levels(problem, t, prev, e, levels, promote=promote)


def action_to_levels(x: NDArray[np.floating]) -> NDArray[np.int64]:
    """[-1, 1] -> relaxed (-0.5, 2.5) -> nearest of {0, 1, 2} (ties round up)."""
    relaxed = 1.0 + RELAXED_HALF_RANGE * np.clip(np.asarray(x, dtype=np.float64), -1.0, 1.0)
    return np.clip(np.floor(relaxed + 0.5), 0, 2).astype(np.int64)


def level_to_action(levels: NDArray) -> NDArray[np.float32]:
    """The centre of each level's interval in the agent's [-1, 1]: 0 -> -2/3, 1 -> 0, 2 -> 2/3."""
    return ((np.asarray(levels, dtype=np.float64) - 1.0) / RELAXED_HALF_RANGE).astype(np.float32)


def observe(problem: P3Problem, e: NDArray, prev: NDArray, t: NDArray | int) -> NDArray[np.float32]:
    """The normalised state [.., 2N + 1] from batteries ``e`` [.., N], levels ``prev`` [.., N], hour t."""
    s = problem.scenario
    heights = np.asarray(s.heights) / s.levels.charge
    e = np.asarray(e, dtype=np.float64)
    tt = np.broadcast_to(np.asarray(t, dtype=np.float64), e.shape[:-1])[..., None]
    obs = np.concatenate(
        [e / problem.table.capacity_wh, heights[np.asarray(prev)], tt / problem.n_hours], axis=-1
    )
    return np.clip(obs, 0.0, 1.0).astype(np.float32)


def state_from_obs(
    problem: P3Problem, obs: NDArray[np.floating]
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    """Invert :func:`observe`: obs [B, 2N + 1] -> (battery Wh [B, N], level [B, N], hour [B]).
    The level is the nearest of the scenario's heights; the hour is rounded."""
    N, T = problem.n_uavs, problem.n_hours
    obs = np.asarray(obs, dtype=np.float64)
    s = problem.scenario
    heights = np.asarray(s.heights, dtype=np.float64) / s.levels.charge
    e = obs[:, :N] * problem.table.capacity_wh
    lv = np.abs(obs[:, N : 2 * N, None] - heights[None, None, :]).argmin(axis=-1).astype(np.int64)
    t = np.rint(obs[:, 2 * N] * T).astype(np.int64)
    return e, lv, np.clip(t, 0, T)


def safe_end_wh(tab: TransitionTable, t: Any, levels: Any, n_hours: int) -> Any:
    """The least battery (Wh) at the end of hour ``t`` of ``n_hours`` at ``levels`` (ints or arrays
    that broadcast) that the repair calls safe: E_min of the level and, where another hour follows,
    enough to land in it and stay above E_min of the ground there."""
    need = tab.e_min_wh[levels]
    if np.ndim(t) == 0:
        if t + 1 < n_hours:
            need = np.maximum(need, tab.e_min_wh[GROUND] + tab.used_wh[t + 1, levels, GROUND])
        return need
    t = np.asarray(t)
    land = tab.e_min_wh[GROUND] + tab.used_wh[np.minimum(t + 1, n_hours - 1), levels, GROUND]
    return np.where(t + 1 < n_hours, np.maximum(need, land), need)


def repair_levels(
    problem: P3Problem,
    t: NDArray | int,
    prev: NDArray,
    e: NDArray,
    levels: NDArray,
    *,
    promote: Promote = "none",
) -> NDArray[np.int64]:
    """Feasibility repair (batched [B, N] or [N]); stated, not part of the paper's DDPG.

    1. Dominated levels are swapped (from ``charging_pays``, the physics, no table of hours):
       charging in an hour where charging pays neither in this hour nor in the next becomes
       landing (a loss now with no paying hour to bridge to; the ground holds 0 W); landing in
       an hour where charging pays becomes charging for a UAV that then ends the hour fuller
       than on the ground (harvest exceeds the hold power, and the battery only counts at the
       end of the day; a full battery keeps none of the harvest, so it may stay landed); serving
       in an hour with no users becomes landing (no users to gain, more power than the
       ground's 0 W).  This is a restriction: it
       can cost a few Wh where a UAV would hold H_Chg for one loss-making hour before
       descending to serve.
    2. An action is *safe* if it keeps C3.1 and a non-empty battery this hour and leaves
       enough to land in the next hour and stay legal there (end >= E_min(ground) + the
       landing's energy).  An unsafe action becomes charging (where charging pays and it is
       safe), else landing; a UAV with no safe action lands.
    3. If fewer than ``min_serving[t]`` serve, the non-serving UAVs that can serve safely and
       end the hour fullest are sent to serve until the floor is met.
    4. ``promote`` only (not the paper): then, one at a time, the fullest non-serving UAV that
       can serve safely *and whose action did not ask to land* (the actor's veto: landing and
       charging are otherwise mostly interchangeable under step 1) is tried as an extra
       server, up to the fewest UAVs that reach 100 % service.  It is kept where the rest of
       the day stays feasible with the greedy baseline finishing it from the state it leaves
       (exact hourly table), and it is worth it: the users it adds this hour (P2 mapping)
       beat C x the Wh it gives up this hour (``promote="marginal"``), or also the objective of the
       rest of the day (users + C x (harvest - consumption), greedy finishing it) beats not
       promoting it (``promote="rollout"``: a one-step rollout of the greedy baseline, for
       full batteries whose charge would spill anyway).  The first candidate not worth it
       ends the hour's promotions.  (Serving one more UAV than the minimum in most daytime
       hours is where the exact optimum gains over the greedy plan.)
    """
    tab = problem.table
    T = problem.n_hours
    extra = promote != "none"
    by_rollout = promote == "rollout"
    single = np.ndim(levels) == 1
    prev2 = np.atleast_2d(prev)
    e2 = np.atleast_2d(np.asarray(e, dtype=np.float64))
    act = np.atleast_2d(np.asarray(levels, dtype=np.int64)).copy()
    asked = act.copy()
    B, N = act.shape
    t0 = int(np.asarray(t).reshape(-1)[0])
    tt = np.full((B, N), t0, dtype=np.int64)
    ok = np.empty((3, B, N), dtype=bool)
    e_end = np.empty((3, B, N))
    for a in range(3):
        ea, _, _, low = tab.step(tt, prev2, np.full((B, N), a), e2)
        e_end[a] = ea
        ok[a] = (ea >= safe_end_wh(tab, t0, a, T) - _TOL) & (low >= -_TOL)
    pays = bool(problem.pays[t0])
    pays_next = bool(problem.pays[t0 + 1]) if t0 + 1 < T else False
    if not pays and not pays_next:
        act = np.where(act == CHARGE, GROUND, act)
    elif pays:  # where this UAV's battery keeps more of the harvest than the ground would
        act = np.where((act == GROUND) & (e_end[CHARGE] > e_end[GROUND] + _TOL), CHARGE, act)
    if problem.total[t0] <= 0:  # nobody to serve: serving only spends energy, the ground holds 0 W
        act = np.where(act == SERVE, GROUND, act)
    chosen_ok = np.take_along_axis(ok, act[None], axis=0)[0]
    fallback = np.where(
        pays & ok[CHARGE], CHARGE, np.where(ok[GROUND], GROUND, np.where(ok[CHARGE], CHARGE, GROUND))
    )
    act = np.where(chosen_ok, act, fallback)
    k = int(problem.min_serving[t0])
    k = N if k < 0 else k
    need_n = k - (act == SERVE).sum(axis=1)
    if (need_n > 0).any():
        score = np.where((act != SERVE) & ok[SERVE], e_end[SERVE], -np.inf)
        order = np.argsort(-score, axis=1, kind="stable")
        rank = np.empty_like(order)
        np.put_along_axis(rank, order, np.arange(N)[None, :].repeat(B, 0), axis=1)
        promote = (rank < need_n[:, None]) & np.isfinite(score)
        act = np.where(promote, SERVE, act)
    if extra and k > 0:
        act = _promote_extra(problem, e2, prev2, e_end, ok[SERVE] & (asked != GROUND), act, t0, by_rollout)
    return act[0] if single else act


def day_value(
    problem: P3Problem, t0: int, prev: NDArray, e: NDArray, act: NDArray, rest: Any = None
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """[B] (feasible, value) of applying ``act`` in hour ``t0`` and ``rest`` after it (levels for
    ``(problem, t, prev, e)``; default the greedy baseline, :func:`policies.greedy.greedy_levels`).

    value = served users + C x (harvest - consumption) over hours t0..T-1 (the evaluator's
    objective on the rest of the day); feasible: C3.1, C3.2 and a non-empty battery hold in
    every one of those hours, all on the exact hourly table.
    """
    from uav_twin.policies.greedy import greedy_levels

    tab = problem.table
    floor = problem.scenario.service.p_min * problem.total
    B = e.shape[0]
    ok = np.ones(B, dtype=bool)
    val = np.zeros(B)
    rest = greedy_levels if rest is None else rest
    lv = act
    for t in range(t0, problem.n_hours):
        if t > t0:
            lv = rest(problem, t, prev, e)
        e_new, stored, used, low = tab.step(t, prev, lv, e)
        n_srv = (lv == SERVE).sum(axis=1)
        served = problem.served[t, np.minimum(n_srv, problem.n_uavs)]
        ok &= ~((e_new < tab.e_min_wh[lv] - _TOL) | (low < -_TOL)).any(axis=1)
        ok &= served >= floor[t] - _TOL
        val += hour_objective(problem.scenario, served, stored.sum(axis=1), used.sum(axis=1))
        e, prev = e_new, lv
    return ok, val


def _promote_extra(
    problem: P3Problem,
    e0: NDArray,
    prev: NDArray,
    e_end: NDArray,
    ok: NDArray,
    act: NDArray,
    t0: int,
    rollout: bool = False,
) -> NDArray[np.int64]:
    """Step 4 of :func:`repair_levels` (batched [B, N]); ``ok`` [B, N] marks the candidates.

    One UAV at a time (the fullest candidate after serving), a promotion is kept where it is
    worth it and the rest of the day stays feasible with the greedy baseline finishing it
    (:func:`day_value`); see :func:`repair_levels` step 4.
    """
    B, N = act.shape
    C = problem.c_energy
    served = problem.served[t0]
    full = int(problem.full_serving[t0])
    cap = N if full < 0 else full
    rows = np.arange(B)
    act = act.copy()
    cand_ok = ok.copy()
    e_srv = e_end[SERVE]
    v_cur = day_value(problem, t0, prev, e0, act)[1] if rollout else np.zeros(B)
    for _ in range(N):
        m = (act == SERVE).sum(axis=1)
        score = np.where((act != SERVE) & cand_ok, e_srv, -np.inf)
        i = np.argmax(score, axis=1)
        go = np.isfinite(score[rows, i]) & (m + 1 <= cap)
        if not go.any():
            break
        trial = act.copy()
        trial[rows[go], i[go]] = SERVE
        feas, v_try = day_value(problem, t0, prev, e0, trial)
        # this hour's rule: the users it adds beat C x the Wh it gives up in this hour
        gain = served[np.minimum(m + 1, N)] - served[np.minimum(m, N)]
        lost = e_end[act[rows, i], rows, i] - e_end[SERVE, rows, i]
        now = gain > C * lost + _TOL
        worth = (now | (v_try > v_cur + 1e-6)) if rollout else now
        keep = go & feas & worth
        act = np.where(keep[:, None], trial, act)
        v_cur = np.where(keep, v_try, v_cur)
        cand_ok[rows[go], i[go]] = False  # promoted, or rejected for this hour
        cand_ok[go & feas & ~worth] = False  # the fullest candidate is not worth it: stop there
    return act


class P3Batch:
    """B copies of the P3 day in lockstep, pure numpy (the throughput path).

    ``shield=True`` (planning only, not the paper): after the repair, each hour's levels pass the
    planning shield (:mod:`policies.p3.shield`); ``comps["shielded"]`` marks the rows it changed."""

    def __init__(
        self,
        problem: P3Problem,
        n_envs: int = 1,
        *,
        repair: Repair = "none",
        order: str = "index",
        start: str = "fixed",
        seed: int | None = None,
        shield: bool = False,
    ):
        self.problem = problem
        self.shield = bool(shield)
        self.n_envs = int(n_envs)
        if start not in START_BATTERIES:
            raise ValueError(f"start must be one of {START_BATTERIES}, got {start!r}")
        self.start = start
        self._rng = np.random.default_rng(seed)
        self.order = check_order(order)
        self.repair_mode = repair_mode(repair)
        self.repair = self.repair_mode != "none"
        rw = problem.scenario.reward
        self.p_c1, self.p_c2 = float(rw.p_c1), float(rw.p_c2)
        self.c1, self.c2 = float(rw.c1), float(rw.c2)
        self.energy_weight = float(rw.energy_weight)
        self.floor = problem.scenario.service.p_min * problem.total
        self.reset()

    def reset(self) -> NDArray[np.float32]:
        N = self.problem.n_uavs
        self.t = 0
        if self.start == "random":  # each day, each UAV: uniform in RANDOM_START of the capacity
            lo, hi = RANDOM_START
            cap = float(self.problem.table.capacity_wh)
            self.e = self._rng.uniform(lo * cap, hi * cap, (self.n_envs, N))
        else:
            self.e = np.broadcast_to(self.problem.initial_wh, (self.n_envs, N)).copy()
        self.prev = np.full((self.n_envs, N), GROUND, dtype=np.int64)
        return self.obs()

    def slots(self) -> NDArray[np.int64]:
        """[B, N]: the UAV in each of the agent's slots for the current state (see ``order``)."""
        if self.order == "index":
            return np.broadcast_to(np.arange(self.problem.n_uavs), self.e.shape)
        return rank_uavs(self.e, self.prev)

    def obs(self) -> NDArray[np.float32]:
        """The agent's state [B, 2N + 1]; under ``order="battery"`` the UAVs are listed fullest first."""
        if self.order == "index":
            return observe(self.problem, self.e, self.prev, self.t)
        perm = self.slots()
        e = np.take_along_axis(self.e, perm, axis=1)
        prev = np.take_along_axis(self.prev, perm, axis=1)
        return observe(self.problem, e, prev, self.t)

    def to_uav_order(self, agent_levels: NDArray, perm: NDArray | None = None) -> NDArray[np.int64]:
        """Levels [B, N] in the agent's slots -> levels per UAV (``perm``: :meth:`slots`, by default
        of the current state)."""
        lv = np.asarray(agent_levels, dtype=np.int64).reshape(self.n_envs, self.problem.n_uavs)
        if self.order == "index":
            return lv
        out = np.empty_like(lv)
        np.put_along_axis(out, self.slots() if perm is None else perm, lv, axis=1)
        return out

    def step_agent_levels(self, agent_levels: NDArray) -> tuple[NDArray[np.float64], dict[str, NDArray]]:
        """:meth:`step_levels` for levels in the agent's slots; adds ``agent_levels`` (applied, slots)."""
        perm = self.slots()
        r, comps = self.step_levels(self.to_uav_order(agent_levels, perm))
        comps["agent_levels"] = (
            comps["levels"] if self.order == "index" else np.take_along_axis(comps["levels"], perm, axis=1)
        )
        return r, comps

    def step_levels(self, levels: NDArray) -> tuple[NDArray[np.float64], dict[str, NDArray]]:
        """Apply levels [B, N] for hour t; returns (reward [B], components)."""
        p = self.problem
        tab = p.table
        t = self.t
        if t >= p.n_hours:
            raise RuntimeError("episode is over: call reset()")
        act = np.asarray(levels, dtype=np.int64).reshape(self.n_envs, p.n_uavs)
        if self.repair:  # ``repair`` switched on by hand over mode 'none' repairs as 'floor'
            mode = getattr(self, "repair_mode", "floor")
            act = apply_repair(p, "floor" if mode == "none" else mode, t, self.prev, self.e, act)
        shielded = np.zeros(self.n_envs, dtype=bool)
        if self.shield:  # the planning shield (policies.p3.shield), after the repair
            from uav_twin.policies.p3.shield import shield_levels

            kept = act
            act = shield_levels(p, t, self.prev, self.e, act)
            shielded = (act != kept).any(axis=1)
        e_end, stored, used, low = tab.step(t, self.prev, act, self.e)
        n_srv = (act == SERVE).sum(axis=1)
        served = p.served[t, np.minimum(n_srv, p.n_uavs)]
        c31 = ((e_end < tab.e_min_wh[act] - _TOL) | (low < -_TOL)).any(axis=1)
        if p.end_target_wh is not None and t == p.n_hours - 1:  # a steady-state day's last hour
            c31 |= misses_end_target(p.end_target_wh, e_end, act)
        c32 = served < self.floor[t] - _TOL
        r1 = np.where(c31, self.p_c1, 0.0) + np.where(c32, self.p_c2, 0.0)
        full = p.full_serving[t]
        r2 = np.where((full >= 0) & (n_srv > full), 0.0, served)
        if p.pays[t]:
            r3 = self.c2 * (act == CHARGE).sum(axis=1).astype(float)
        else:
            r3 = self.c1 * (act == GROUND).sum(axis=1).astype(float)
        energy = (stored - used).sum(axis=1)
        r3 = r3 + self.energy_weight * p.c_energy * energy
        self.e, self.prev, self.t = e_end, act, t + 1
        comps = {
            "r1": r1,
            "r2": r2,
            "r3": r3,
            "served": served,
            "energy_wh": energy,
            "objective": hour_objective(p.scenario, served, energy, 0.0),  # the evaluator's, this hour
            "c31": c31,
            "c32": c32,
            "levels": act,
            "shielded": shielded,
        }
        return r1 + r2 + r3, comps

    def step(
        self, actions: NDArray
    ) -> tuple[NDArray[np.float32], NDArray[np.float64], bool, dict[str, NDArray]]:
        """Actions in [-1, 1] [B, N] -> (obs, reward, done, components)."""
        r, comps = self.step_agent_levels(action_to_levels(actions))
        return self.obs(), r, self.t >= self.problem.n_hours, comps


class P3Env(gym.Env):
    """The single-episode gymnasium view of :class:`P3Batch` (Sec. IV-B)."""

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(self, problem: P3Problem, *, repair: Repair = "none", order: str = "index"):
        super().__init__()
        self.problem = problem
        N = problem.n_uavs
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(2 * N + 1,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(N,), dtype=np.float32)
        self._core = P3Batch(problem, 1, repair=repair, order=order)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        return self._core.reset()[0], {}

    def step(self, action):
        obs, r, done, comps = self._core.step(np.asarray(action, dtype=np.float64)[None, :])
        info = {k: (v[0] if isinstance(v, np.ndarray) else v) for k, v in comps.items()}
        return obs[0], float(r[0]), bool(done), False, info
