"""One P3 instance (scenario + P2 mapping), precomputed once for every planner.

Everything the planners need (the hourly transition table, the users served by m = 0..N
serving UAVs, the minimum serving count per hour, where charging pays) comes from
:mod:`twin.model.physics` and :mod:`twin.model.evaluate`; nothing here restates the energy model.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.evaluate import Evaluation, evaluate, min_serving
from uav_twin.twin.model.mapping import ServiceMap
from uav_twin.twin.model.physics import TransitionTable, charging_pays, transition_table
from uav_twin.twin.model.scenario import Scenario


@dataclass(frozen=True)
class P3Problem:
    """A P3 instance.  Arrays are per hour ``[T]`` or ``[T, N + 1]`` (m = 0..N)."""

    scenario: Scenario
    table: TransitionTable
    served: NDArray[np.float64]  # [T, N+1] users served by m serving UAVs
    total: NDArray[np.float64]  # [T]
    min_serving: NDArray[np.int64]  # [T] fewest serving UAVs meeting p_min (-1: none do)
    full_serving: NDArray[np.int64]  # [T] fewest serving UAVs reaching 100 % service (-1: none)
    pays: NDArray[np.bool_]  # [T] charging pays (harvest > hold power) in hour t
    start_wh: NDArray[np.float64] | None = None  # [N] batteries at 00:00, Wh (None: the scenario's)
    max_serving: int | None = None  # most UAVs serving at once (the mapping's m; None: N)
    #: [N] Wh, or None: the day must end on the ground with its sorted batteries dominating these
    #: (a steady-state day's start: :meth:`steady_from`); a day that does not is infeasible
    end_target_wh: NDArray[np.float64] | None = None

    @property
    def n_uavs(self) -> int:
        return int(self.served.shape[1] - 1)

    @property
    def n_hours(self) -> int:
        return int(self.served.shape[0])

    @property
    def c_energy(self) -> float:
        return float(self.scenario.service.c_energy)

    @property
    def serving_cap(self) -> int:
        """Most UAVs that serve at once: the mapping's largest m (a larger fleet's others are spares)."""
        return self.n_uavs if self.max_serving is None else min(int(self.max_serving), self.n_uavs)

    @property
    def initial_wh(self) -> NDArray[np.float64]:
        """[N] each UAV's battery at the start of the day, Wh."""
        if self.start_wh is not None:
            return np.asarray(self.start_wh, dtype=float)
        return np.full(self.n_uavs, float(self.scenario.battery.initial_wh))

    def starting_from(self, start_wh: ArrayLike | None) -> P3Problem:
        """The same instance with the day starting from batteries ``start_wh`` [N], Wh."""
        if start_wh is None:
            return replace(self, start_wh=None, end_target_wh=None)
        e = np.asarray(start_wh, dtype=float)
        if e.shape != (self.n_uavs,):
            raise ValueError(f"start_wh: expected {self.n_uavs} batteries, got shape {e.shape}")
        return replace(self, start_wh=np.minimum(e, self.table.capacity_wh), end_target_wh=None)

    def steady_from(self, start_wh: ArrayLike) -> P3Problem:
        """The day from ``start_wh`` [N] that must end where it can start again: on the ground, its
        sorted batteries dominating ``start_wh`` (a steady-state day's problem)."""
        p = self.starting_from(start_wh)
        return replace(p, end_target_wh=p.initial_wh.copy())

    @property
    def n_days(self) -> int:
        return -(-self.n_hours // 24)

    def day(self, d: int) -> P3Problem:
        """Day ``d`` of a multi-day instance (hours 24 d .. 24 d + 23) as a one-day instance of its own:
        the same tables, sliced, and a scenario for that date; it starts from the scenario's batteries
        (see :meth:`starting_from`)."""
        if not 0 <= d < self.n_days:
            raise ValueError(f"day {d}: outside 0..{self.n_days - 1}")
        a, b = 24 * d, min(24 * (d + 1), self.n_hours)
        if (a, b) == (0, self.n_hours):
            return replace(self, start_wh=None)
        tab = self.table
        cut = {f: getattr(tab, f)[a:b] for f in ("transit_s", "used_wh", "harvest_wh", "peak_wh", "low_wh")}
        return replace(
            self,
            scenario=day_scenario(self.scenario, d),
            table=replace(tab, **cut),
            served=self.served[a:b],
            total=self.total[a:b],
            min_serving=self.min_serving[a:b],
            full_serving=self.full_serving[a:b],
            pays=self.pays[a:b],
            start_wh=None,
            end_target_wh=None,
        )

    def evaluate(self, schedule: ArrayLike) -> Evaluation:
        """Score ``schedule`` [T, N] with the one evaluator (:func:`twin.model.evaluate.evaluate`)."""
        return evaluate(
            self.scenario, schedule, self.served, self.total, table=self.table, initial_wh=self.start_wh,
            end_target_wh=self.end_target_wh,
        )  # fmt: skip


def day_scenario(scenario: Scenario, d: int) -> Scenario:
    """Day ``d`` of a multi-day scenario as a one-day scenario of its own (its date, its hours)."""
    import datetime as dt

    a, b = 24 * d, min(24 * (d + 1), scenario.fleet.n_hours)
    cf = scenario.solar.cloud_factor
    date = dt.date.fromisoformat(scenario.site.date) + dt.timedelta(days=d)
    return scenario.override(
        **{
            "fleet.n_hours": b - a,
            "users.per_hour": tuple(scenario.users.per_hour[a:b]),
            "solar.cloud_factor": tuple(cf[a:b]) if len(cf) > 24 else tuple(cf),
            "site.date": date.isoformat(),
        }
    )


def check_mapping(scenario: Scenario, mapping: ServiceMap, source: str = "mapping") -> None:
    """Raise a one-line :class:`UavTwinError` if ``mapping`` does not cover the scenario's day.

    A fleet larger than the mapping's m is allowed: at most ``mapping.max_uavs`` UAVs serve at once
    and the others are spares (see :func:`make_problem`); a 24-hour mapping repeats each day of a
    multi-day horizon (:meth:`ServiceMap.over_hours`)."""
    T = scenario.fleet.n_hours
    area = mapping.meta.get("area_m") if isinstance(mapping.meta, dict) else None
    if area is not None and abs(float(area) - scenario.radio.area_m) > 1e-6:
        raise UavTwinError(
            f"{source}: made for a {float(area):g} m area, the scenario's radio.area_m is "
            f"{scenario.radio.area_m:g} m (make its mapping with 'uav-twin p2 --scenario ... --out "
            "map.json' and pass --mapping map.json)"
        )
    if mapping.n_hours < T and mapping.n_hours != 24:
        raise UavTwinError(
            f"{source}: has {mapping.n_hours} hours, the scenario plans {T} (make a mapping for "
            f"fleet.n_hours = {T} with 'uav-twin p2')"
        )


def make_problem(scenario: Scenario, mapping: ServiceMap, source: str = "mapping") -> P3Problem:
    """Build the instance; the mapping is cut to the scenario's hours and m = 0..N.

    A fleet larger than the mapping's m (N > M): at most M UAVs serve at once, the others are
    spares; ``served`` is padded with m = M's users (as the evaluator counts more servers)."""
    check_mapping(scenario, mapping, source)
    N, T = scenario.fleet.n_uavs, scenario.fleet.n_hours
    mapping = mapping.over_hours(T)
    M = min(N, mapping.max_uavs)
    served = mapping.served_array()[:T, : M + 1]
    served = np.concatenate([served, np.repeat(served[:, -1:], N - M, axis=1)], axis=1)
    prob = problem_from_tables(scenario, served, mapping.total_users[:T])
    return prob if M == N else replace(prob, max_serving=M)


def problem_from_tables(scenario: Scenario, served: ArrayLike, total: ArrayLike) -> P3Problem:
    """The instance from P2's tables as arrays: ``served`` [T][N+1] users per hour and serving UAVs,
    ``total`` [T] users per hour."""
    served = np.asarray(served, dtype=float)
    total = np.asarray(total, dtype=float)
    table = transition_table(scenario)
    mins = min_serving(served, total, scenario.service.p_min)
    full = min_serving(served, total, 1.0)
    return P3Problem(
        scenario=scenario,
        table=table,
        served=served,
        total=total,
        min_serving=mins,
        full_serving=full,
        pays=charging_pays(scenario, table),
    )
