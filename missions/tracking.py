"""Each vehicle's state as its messages tell it: one :class:`VehicleState` per UAV, written only by
the :class:`Tracker` (its handlers, and the few changes the bring-up makes through its methods); every
other part of the run reads it."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

from uav_twin.missions import gcs
from uav_twin.missions.clocks import VehicleClocks
from uav_twin.missions.dialects import DIALECTS, Dialect
from uav_twin.missions.events import RunEvents
from uav_twin.missions.items import level_of_alt
from uav_twin.missions.routing import Publish
from uav_twin.missions.shadow import EnergyMeter, EnergyShadow
from uav_twin.missions.summary.schema import rounded
from uav_twin.twin.model import physics
from uav_twin.twin.model.scenario import Scenario

#: the mode names of a vehicle flying its mission (PX4, ArduPilot)
AUTO_MODES = ("AUTO.MISSION", "AUTO")


@dataclass
class VehicleState:
    """One UAV as the run knows it from its messages."""

    index: int
    dialect: Dialect | None = None  # its autopilot's (from HEARTBEAT.autopilot, then the bring-up's)
    mode: str | None = None  # its dialect's name of HEARTBEAT.custom_mode
    armed: bool | None = None
    landed: int | None = None  # EXTENDED_SYS_STATE.landed_state
    last_heartbeat: float = 0.0  # wall s (monotonic) of its latest HEARTBEAT; 0: none yet
    level: int = physics.GROUND  # by its altitude above home (-1: between levels)
    battery_wh: float = math.nan  # NAMED_VALUE_FLOAT BATT_WH, or its energy shadow's battery
    current: int = 0  # MISSION_CURRENT.seq
    home: tuple[int, int] | None = None  # HOME_POSITION (lat, lon), 1e-7 deg
    readiness: dict[str, Any] = field(default_factory=dict)  # what its dialect's ``ready`` reads
    shadow: EnergyShadow | None = None  # the energy model over its flown motion (see begin_shadows)
    meter: EnergyMeter | None = None  # the energy it measured itself, beside its shadow
    stands_in: bool = True  # its shadow's battery is its battery (it reports none of its own)

    @property
    def in_mission(self) -> bool:
        """Is it flying its mission (in its autopilot's mission mode)?"""
        return self.mode in AUTO_MODES


class Tracker:
    """Writes each vehicle's :class:`VehicleState` from its messages (:meth:`table`).  ``publish``
    gets the energy shadow's samples as ``TWIN_BATTERY`` messages (vehicle, fields, plan time ns)."""

    def __init__(self, n: int, scenario: Scenario, clock: VehicleClocks, events: RunEvents, publish: Publish):
        self.scenario, self.clock, self.events = scenario, clock, events
        self.publish = publish
        self.states = [VehicleState(i) for i in range(n)]

    # ------------------------------------------------------------------ what the bring-up sets
    def set_dialects(self, dialects: list[Dialect]) -> None:
        """Each vehicle's dialect as the bring-up identified it."""
        for st, d in zip(self.states, dialects, strict=True):
            st.dialect = d

    def begin_shadows(
        self,
        e0_wh: list[float | None],
        t0_s: float,
        t1_s: float,
        model: Scenario | None = None,
        own: list[bool] | None = None,
    ) -> None:
        """An energy shadow (on ``model``'s airframe; None: the plan's) and an energy meter from
        simulated ``t0_s`` to ``t1_s`` for each vehicle with a start battery in ``e0_wh``; ``own[i]``:
        vehicle i reports its own battery, so its shadow only judges its energy."""
        for k, (st, e0) in enumerate(zip(self.states, e0_wh, strict=True)):
            if e0 is not None:
                st.shadow = EnergyShadow(model or self.scenario, e0, t0_s)
                st.meter = EnergyMeter(t0_s, t1_s)
                st.stands_in = not (own and own[k])

    def heard_from(self, now: float) -> None:
        """Each vehicle counts as heard from ``now`` (wall s) if it never was (the day's start)."""
        for st in self.states:
            st.last_heartbeat = st.last_heartbeat or now

    # ------------------------------------------------------------------ handlers
    def heartbeat_seen(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        self.states[i].last_heartbeat = time.monotonic()

    def heartbeat(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        """Status, dialect (its clock), mode and arming; changes of mode and arming are logged."""
        st = self.states[i]
        st.readiness["system_status"] = d["system_status"]
        if st.dialect is None and d["autopilot"] in DIALECTS:
            st.dialect = DIALECTS[d["autopilot"]]
            self.clock.set_mode(i, st.dialect.clock)
        dia = st.dialect
        mode = dia.mode_name(d["custom_mode"]) if dia is not None else f"mode {d['custom_mode']}"
        armed = bool(d["base_mode"] & gcs.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if mode != st.mode:
            if st.mode is not None:
                self.events.note(f"uav{i}: mode {st.mode} -> {mode}", t_ns)
            st.mode = mode
        if armed != st.armed:
            if st.armed is not None:
                self.events.note(f"uav{i}: {'armed' if armed else 'disarmed'}", t_ns)
            st.armed = armed

    def position(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        self.states[i].level = level_of_alt(self.scenario, d["relative_alt"] / 1000.0)

    def shadow(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        """Advance vehicle ``i``'s energy shadow (if it has one) with this GLOBAL_POSITION_INT; its new
        states are published as ``TWIN_BATTERY``."""
        st = self.states[i]
        sh = st.shadow
        if sh is None:
            return
        t = (t_ns - self.clock.epoch_ns) / 1e9
        vz_up = -d["vz"] / 100.0  # NED cm/s -> m/s up
        vh = math.hypot(d["vx"], d["vy"]) / 100.0
        known = st.landed not in (None, gcs.mavlink.MAV_LANDED_STATE_UNDEFINED)  # else: by the altitude
        down = st.landed == gcs.mavlink.MAV_LANDED_STATE_ON_GROUND or st.armed is False
        times = sh.sample(t, d["relative_alt"] / 1000.0, vz_up, vh, down if known else None)
        m = st.meter
        for k, ts in enumerate(times):
            start = k < len(times) - 1
            b, h, u = sh.start if start else (sh.battery_wh, sh.harvest_wh, sh.used_wh)
            rec = {
                "battery_wh": round(b, 4),
                "harvest_wh": round(h, 4),
                "used_wh": round(u, 4),
                "power_w": round(sh.power_w, 3),
                "model_wh": 0.0 if start else round(sh.drawn_wh, 4),
                "vehicle_wh": rounded(m.used_wh) if m else None,
                "vehicle_w": rounded(m.power_w, 3) if m else None,
                "stands_in": st.stands_in,
            }
            self.publish(i, "TWIN_BATTERY", rec, self.clock.epoch_ns + round(ts * 1e9))
        if st.stands_in:
            st.battery_wh = sh.battery_wh

    def battery_status(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        if (m := self.states[i].meter) is not None:
            m.battery_status((t_ns - self.clock.epoch_ns) / 1e9, d)

    def sys_status(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        if (m := self.states[i].meter) is not None:
            m.sys_status((t_ns - self.clock.epoch_ns) / 1e9, d)

    def landed(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        self.states[i].landed = d["landed_state"]

    def current(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        self.states[i].current = d["seq"]

    def named_value(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        st = self.states[i]
        if d["name"] == "BATT_WH":
            st.battery_wh = d["value"]
        elif st.meter is not None:
            st.meter.named_value((t_ns - self.clock.epoch_ns) / 1e9, d["name"], d["value"])

    def home(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        st = self.states[i]
        st.home = (d["latitude"], d["longitude"])
        st.readiness["home"] = True

    def gps(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        self.states[i].readiness["fix"] = d["fix_type"]

    def ekf(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        self.states[i].readiness["ekf_flags"] = d["flags"]
