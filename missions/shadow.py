"""The energy shadow: :mod:`twin.model.physics` run on a real vehicle's telemetry.

A real autopilot's battery is not the paper's, so for a vehicle that reports no battery energy of its
own (the twin does: NAMED_VALUE_FLOAT BATT_WH), the executor integrates the paper's power model over the
vehicle's flown motion: each GLOBAL_POSITION_INT gives the altitude above home and the vertical and
horizontal speeds, the power until the next sample is ``physics.total_power`` at those speeds in the
air (none on the ground, assumption A3), and solar harvest (``physics.harvest_energy``, exact over the
interval) is added while the vehicle holds at the charging level, the battery capped at its capacity.
The result is what the plan's battery would have been on this flight: the summary compares it with the
plan's prediction, hour by hour.  ``drawn_wh`` is the model's consumption over the flight uncapped (what
the summary's ``energy`` block lists as ``model_wh``).

:class:`EnergyMeter` is the other side: the consumption the vehicle itself measured since the same
instant, from what it reports (the twin's NAMED_VALUE_FLOAT E_USED, else BATTERY_STATUS energy_consumed,
else current_consumed times the pack voltage, else SYS_STATUS voltage times current integrated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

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
    drawn_wh: float = 0.0  # the model's consumption since t0_s, not capped by an empty battery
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
        self.drawn_wh += used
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


#: the vehicle's energy counters, best first
METER_SOURCES = ("E_USED", "energy_consumed", "current_consumed", "sys_status")
#: currents (cA) that say "not measured": MAVLink's -1, and PX4's -1 A (its battery simulator, SIH)
NO_CURRENT_CA = (-1, -100)
_NONE = (math.nan, math.nan)


@dataclass
class EnergyMeter:
    """The energy one vehicle measured itself, Wh, from simulated ``t0_s`` on.

    Each counter's reading at its first sample at or after ``t0_s`` is its zero; :attr:`used_wh` is
    the best counter's rise since then (:data:`METER_SOURCES` order), NaN while no counter has a
    sample in the window (``t0_s`` to ``t1_s``, simulated s since 00:00).  A battery monitor's
    counter (BATTERY_STATUS, SYS_STATUS) is net of any charging current; the twin's E_USED is its
    gross consumption.  ``power_w``: the latest V x I the vehicle reported (W).  A negative counter
    and a current of :data:`NO_CURRENT_CA` are no measurement (PX4 SIH's battery simulator drains by
    time, reporting -1 A and a falling current_consumed: its consumption is unknown)."""

    t0_s: float
    t1_s: float = math.inf
    power_w: float = math.nan
    _zero: dict[str, float] = field(default_factory=dict)  # counter -> its reading at t0 (Wh)
    _now: dict[str, float] = field(default_factory=dict)  # counter -> its latest reading (Wh)
    _vi: tuple[float, float] = _NONE  # SYS_STATUS: (sim s, W) of its previous sample
    _sys_wh: float = 0.0  # SYS_STATUS V x I integrated since the first sample

    @property
    def used_wh(self) -> float:
        for name in METER_SOURCES:
            if name in self._now:
                return self._now[name] - self._zero[name]
        return math.nan

    @property
    def source(self) -> str | None:
        """The counter :attr:`used_wh` reads (None: none yet)."""
        return next((n for n in METER_SOURCES if n in self._now), None)

    def _read(self, name: str, t_s: float, wh: float) -> None:
        if not self.t0_s <= t_s <= self.t1_s or not math.isfinite(wh):
            return
        if name not in self._zero:
            self._zero[name] = wh
        self._now[name] = wh

    def named_value(self, t_s: float, name: str, value: float) -> None:
        """NAMED_VALUE_FLOAT ``name``: E_USED is the twin's consumption, Wh."""
        if name == "E_USED":
            self._read("E_USED", t_s, value)

    def battery_status(self, t_s: float, d: dict) -> None:
        """BATTERY_STATUS: energy_consumed (hJ), else current_consumed (mAh) at the pack voltage."""
        volt = d["voltages"][0] if d.get("voltages") else 65535
        if 0 < volt < 65535 and d.get("current_battery", -1) not in NO_CURRENT_CA:
            self.power_w = volt / 1e3 * d["current_battery"] / 1e2
        if d.get("energy_consumed", -1) >= 0:
            self._read("energy_consumed", t_s, d["energy_consumed"] / 36.0)
        elif d.get("current_consumed", -1) >= 0 and 0 < volt < 65535:
            self._read("current_consumed", t_s, d["current_consumed"] / 1e3 * volt / 1e3)

    def sys_status(self, t_s: float, d: dict) -> None:
        """SYS_STATUS voltage_battery (mV) x current_battery (cA), integrated (trapezoids)."""
        volt, amp = d["voltage_battery"], d["current_battery"]
        if not (0 < volt < 65535) or amp in NO_CURRENT_CA:
            return
        w = volt / 1e3 * amp / 1e2
        t_prev, w_prev = self._vi
        if math.isfinite(t_prev) and t_s > t_prev:
            self._sys_wh += (w + w_prev) / 2.0 * (t_s - t_prev) / physics.SECONDS_PER_HOUR
        self._vi = (t_s, w)
        self.power_w = w
        self._read("sys_status", t_s, self._sys_wh)
