"""One P3 instance (scenario + P2 mapping), precomputed once for every planner.

Everything the planners need (the hourly transition table, the users served by m = 0..N
serving UAVs, the minimum serving count per hour, where charging pays) comes from
:mod:`twin.physics` and :mod:`twin.evaluate`; nothing here restates the energy model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uav_twin.twin.errors import UavTwinError
from uav_twin.twin.evaluate import Evaluation, evaluate, min_serving
from uav_twin.twin.mapping import ServiceMap
from uav_twin.twin.physics import TransitionTable, charging_pays, transition_table
from uav_twin.twin.scenario import Scenario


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

    @property
    def n_uavs(self) -> int:
        return int(self.served.shape[1] - 1)

    @property
    def n_hours(self) -> int:
        return int(self.served.shape[0])

    @property
    def c_energy(self) -> float:
        return float(self.scenario.service.c_energy)

    def evaluate(self, schedule: ArrayLike) -> Evaluation:
        """Score ``schedule`` [T, N] with the one evaluator (:func:`twin.evaluate.evaluate`)."""
        return evaluate(self.scenario, schedule, self.served, self.total, table=self.table)


def check_mapping(scenario: Scenario, mapping: ServiceMap, source: str = "mapping") -> None:
    """Raise a one-line :class:`UavTwinError` if ``mapping`` does not fit the scenario's fleet/day."""
    N, T = scenario.fleet.n_uavs, scenario.fleet.n_hours
    if mapping.n_hours < T:
        raise UavTwinError(
            f"{source}: has {mapping.n_hours} hours, the scenario plans {T} (make a mapping for "
            f"fleet.n_hours = {T} with 'uav-twin p2')"
        )
    if mapping.max_uavs < N:
        raise UavTwinError(
            f"{source}: covers m = 0..{mapping.max_uavs} serving UAVs, the fleet has {N} "
            f"(pass --uavs {mapping.max_uavs} or make a mapping for {N} UAVs with 'uav-twin p2')"
        )


def make_problem(scenario: Scenario, mapping: ServiceMap, source: str = "mapping") -> P3Problem:
    """Build the instance; the mapping is cut to the scenario's hours and m = 0..N."""
    check_mapping(scenario, mapping, source)
    N, T = scenario.fleet.n_uavs, scenario.fleet.n_hours
    served = mapping.served_array()[:T, : N + 1].copy()
    return problem_from_tables(scenario, served, mapping.total_users[:T])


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
