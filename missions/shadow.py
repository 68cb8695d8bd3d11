"""The energy shadow: :mod:`twin.model.physics` run on a real vehicle's telemetry.

A real autopilot's battery is not the paper's, so for a vehicle that reports no battery energy of its
own (the twin does: NAMED_VALUE_FLOAT BATT_WH), the executor integrates the paper's power model over the
vehicle's flown motion: each GLOBAL_POSITION_INT gives the altitude above home and the vertical and
horizontal speeds, the power until the next sample is ``physics.total_power`` at those speeds in the
air (none on the ground, assumption A3), and solar harvest (``physics.harvest_energy``, exact over the
interval) is added while the vehicle holds at the charging level, the battery capped at its capacity.
The result is what the plan's battery would have been on this flight: the summary compares it with the
plan's prediction, hour by hour.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from uav_twin.twin.model import physics
from uav_twin.twin.model.scenario import Scenario

AIR_M = 1.0  # above this (m over home) the vehicle flies
HOLD_MPS = 0.5  # below this speed (m/s, each axis) at the charging level it holds and harvests
CHARGE_TOL_M = 5.0  # the charging level's band (as the executor's level_of_alt)


@dataclass
class EnergyShadow:
    """One vehicle's shadow battery, Wh, from ``t0_s`` (simulated s since 00:00) at ``e0_wh``."""

    scenario: Scenario
    e0_wh: float
    t0_s: float
    battery_wh: float = math.nan
    harvest_wh: float = 0.0
    used_wh: float = 0.0
    power_w: float = 0.0
    _t: float = math.nan
    _harvesting: bool = False
    start: tuple[float, float, float] = (math.nan, math.nan, math.nan)  # (battery, harvest, used) at t0_s

    def __post_init__(self) -> None:
        self.battery_wh = self.e0_wh

    def sample(
        self, t_s: float, rel_alt_m: float, vz_up_mps: float, vh_mps: float, on_ground: bool | None = None
    ) -> list[float]:
        """Advance to ``t_s`` with the motion of the previous sample, then take this one's; returns the
        times (simulated s) of the shadow's new states: none before ``t0_s``, ``t0_s`` itself (the start)
        with the first sample after it.  ``on_ground``: what the vehicle says (its landed state), which
        beats the altitude (a barometer drifts by metres on the ground: PX4 SIH up to +4 m); None:
        above :data:`AIR_M` it flies."""
        if t_s < self.t0_s:
            return []
        first = not math.isfinite(self._t)
        t_prev = self.t0_s if first else self._t
        if first:
            self.start = (self.battery_wh, self.harvest_wh, self.used_wh)
        if t_s > t_prev:
            self._spend(t_prev, t_s)
        self._t = max(t_s, t_prev)
        s = self.scenario
        air = rel_alt_m > AIR_M if on_ground is None else not on_ground
        self.power_w = float(physics.total_power(s, vh_mps, vz_up_mps)) if air else 0.0
        at_charge = abs(rel_alt_m - (s.levels.charge - s.levels.ground)) <= CHARGE_TOL_M
        self._harvesting = air and at_charge and abs(vz_up_mps) < HOLD_MPS and vh_mps < HOLD_MPS
        return [self.t0_s, t_s] if first and t_s > self.t0_s else [t_s]

    def _spend(self, a: float, b: float) -> None:
        s = self.scenario
        used = self.power_w * (b - a) / physics.SECONDS_PER_HOUR
        h = float(physics.harvest_energy(s, a / 3600.0, b / 3600.0)) if self._harvesting else 0.0
        e = self.battery_wh + h - used
        cap = s.battery.capacity_wh
        if e > cap:  # what the full battery cannot store is not harvested
            h -= e - cap
            e = cap
        if e < 0.0:
            used += e
            e = 0.0
        self.battery_wh, self.harvest_wh, self.used_wh = e, self.harvest_wh + h, self.used_wh + used
