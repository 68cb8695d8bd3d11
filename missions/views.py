"""What the log shows beside the raw MAVLink, for Foxglove: each UAV's LocationFix and FrameTransform
(every ``location_every_s`` of simulated time), the fleet's SceneUpdate (every ``scene_every_s``), the
energy shadow's battery beside the vehicle's measured consumption (``/uav<i>/twin/battery``), the
plan's battery at each hour end of the window (``/plan/battery``, written when the day begins), the UAVs
serving against the plan's (``/fleet/serving``, with each scene) and the ground station's protocol
retries (``/executor/retries``)."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pymap3d

from uav_twin.missions import gcs
from uav_twin.missions.clocks import VehicleClocks
from uav_twin.missions.items import home_xy
from uav_twin.missions.mcaplog import McapLog, scene_entity
from uav_twin.missions.plan import Plan
from uav_twin.missions.summary import LOG_INFO, SHADOW_TOPIC
from uav_twin.missions.tracking import VehicleState
from uav_twin.twin.model import physics
from uav_twin.twin.model.evaluate import min_serving

SHADOW_SCHEMA = {
    "title": "uavtwin.ShadowBattery",
    "description": "The executor's energy shadow (twin.model.physics over this vehicle's flown motion, on "
    "the run's energy model) beside the energy the vehicle measured itself; energies since the window began",
    "type": "object",
    "properties": {
        "battery_wh": {"type": "number", "description": "battery the model gives, Wh"},
        "harvest_wh": {"type": "number", "description": "solar energy stored since the window began, Wh"},
        "used_wh": {"type": "number", "description": "energy used since the window began, Wh"},
        "power_w": {"type": "number", "description": "power the model draws now, W"},
        "model_wh": {
            "type": "number",
            "description": "the model's consumption since the window began, not capped by an "
            "empty battery, Wh",
        },
        "vehicle_wh": {
            "type": ["number", "null"],
            "description": "the consumption the vehicle measured since the window began (E_USED, "
            "BATTERY_STATUS energy_consumed or current_consumed, SYS_STATUS V x I), Wh; null: it "
            "reports none",
        },
        "vehicle_w": {
            "type": ["number", "null"],
            "description": "the power the vehicle reports drawing now (V x I), W; null: it reports none",
        },
        "stands_in": {
            "type": "boolean",
            "description": "battery_wh is the vehicle's battery of record (it reports none of its "
            "own); false: the vehicle reports its own and this shadow only judges its energy "
            "(run --energy-model)",
        },
    },
    "required": ["battery_wh", "harvest_wh", "used_wh"],
}
RETRY_SCHEMA = {
    "title": "uavtwin.Retry",
    "description": "A protocol retry of the executor (a step resent after its timeout, an item re-requested)",
    "type": "object",
    "properties": {
        "uav": {"type": "integer"},
        "what": {"type": "string"},
        "retries": {"type": "integer", "description": "retries of this UAV's link so far"},
        "wall_s": {"type": "number", "description": "monotonic wall clock, s"},
    },
    "required": ["uav", "what", "retries"],
}
PLAN_BATTERY_SCHEMA = {
    "title": "uavtwin.PlanBattery",
    "description": "The plan's predicted battery of every UAV at an hour's end (twin.model.evaluate)",
    "type": "object",
    "properties": {
        "hour_end": {"type": "integer", "description": "the hour boundary, hours since 00:00 local"},
        "battery_wh": {"type": "array", "items": {"type": "number"}, "description": "per UAV, Wh"},
    },
    "required": ["hour_end", "battery_wh"],
}
SERVING_SCHEMA = {
    "title": "uavtwin.Serving",
    "description": "UAVs at the serving level now, against the plan's for this hour and the service floor's",
    "type": "object",
    "properties": {
        "serving": {"type": "integer", "description": "UAVs at the serving level"},
        "planned": {"type": "integer", "description": "UAVs the plan has serving this hour"},
        "min_serving": {"type": "integer", "description": "fewest serving UAVs meeting p_min this hour"},
    },
    "required": ["serving", "planned", "min_serving"],
}
ENU_CACHE_MAX = 100_000  # positions remembered (UAVs hover most of the day: the same lat/lon again)


class LogViews:
    """The Foxglove views of the run's log, from the messages and the vehicles' state."""

    def __init__(
        self,
        plan: Plan,
        log: McapLog,
        clock: VehicleClocks,
        states: list[VehicleState],
        location_every_s: float,
        scene_every_s: float,
    ):
        self.plan, self.log, self.clock, self.states = plan, log, clock, states
        self.origin = plan.origin
        s = plan.scenario
        self.coverage_m = s.radio.coverage_radius_m
        self.location_every_s, self.scene_every_s = location_every_s, scene_every_s
        n = len(states)
        self.enu = [(*home_xy(s, i), 0.0) for i in range(n)]  # m east, north, up of the origin
        self.yaw = [0.0] * n  # rad, clockwise from north
        self.next_location = [0.0] * n  # sim s
        self.next_scene = 0.0  # sim s
        self._enu_cache: dict[tuple[int, int], tuple[float, float]] = {}
        self.planned = (plan.schedule_array() == physics.SERVE).sum(axis=1)  # [T] UAVs serving per hour
        self.min_serving = np.maximum(min_serving(plan.served_users, plan.total_users, s.service.p_min), 0)

    def plan_battery(self, first_hour: int, last_hour: int) -> None:
        """The plan's battery at the hour ends from ``first_hour``:00 to ``last_hour``:00 on
        ``/plan/battery`` (stamped at those hour ends: Foxglove plots them against the flown one)."""
        plan = self.plan
        pred = np.asarray(plan.predicted.get("battery_wh") or plan.evaluate().battery_end_wh)
        for b in range(max(1, first_hour), last_hour + 1):
            rec = {"hour_end": b, "battery_wh": [round(float(v), 3) for v in pred[b - 1]]}
            t_ns = self.clock.epoch_ns + b * 3_600_000_000_000
            self.log.write("/plan/battery", PLAN_BATTERY_SCHEMA, rec, t_ns)

    def attitude(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        self.yaw[i] = d["yaw"] or 0.0

    def position(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        """LocationFix and FrameTransform of UAV ``i``, and the scene, when theirs are due."""
        t = (t_ns - self.clock.epoch_ns) / 1e9
        if t < self.next_location[i]:
            return
        self.next_location[i] = t + self.location_every_s
        alt = d["relative_alt"] / 1000.0
        lat, lon = d["lat"] / 1e7, d["lon"] / 1e7
        en = self._east_north(d["lat"], d["lon"])
        self.enu[i] = (en[0], en[1], alt)
        self.log.location(i, lat, lon, d["alt"] / 1000.0, t_ns)
        half = self.yaw[i] / 2.0  # ENU yaw: heading (clockwise from north) -> counter-clockwise from east
        yaw_enu = math.pi / 2 - 2 * half
        self.log.transform(
            "site", f"uav{i}", self.enu[i], (0.0, 0.0, math.sin(yaw_enu / 2), math.cos(yaw_enu / 2)), t_ns
        )
        if t >= self.next_scene:
            self.next_scene = t + self.scene_every_s
            self._scene(t_ns)

    def _east_north(self, lat_e7: int, lon_e7: int) -> tuple[float, float]:
        key = (lat_e7, lon_e7)
        en = self._enu_cache.get(key)
        if en is None:
            e, n, _ = pymap3d.geodetic2enu(lat_e7 / 1e7, lon_e7 / 1e7, self.origin[2], *self.origin)
            en = (float(e), float(n))
            if len(self._enu_cache) > ENU_CACHE_MAX:
                self._enu_cache.clear()
            self._enu_cache[key] = en
        return en

    def _scene(self, t_ns: int) -> None:
        ents = []
        for k, st in enumerate(self.states):
            lv = st.level
            name = physics.LEVEL_NAMES[lv] if lv >= 0 else "moving"
            b = st.battery_wh
            label = f"uav{k} {name}" + ("" if math.isnan(b) else f" {b:.0f} Wh")
            ents.append(scene_entity(k, self.enu[k], lv, self.coverage_m, label, t_ns))
        self.log.scene(ents, t_ns)
        h = min(max(0, int((t_ns - self.clock.epoch_ns) // 3_600_000_000_000)), len(self.planned) - 1)
        serving = sum(1 for st in self.states if st.level == physics.SERVE)
        rec = {"serving": serving, "planned": int(self.planned[h]), "min_serving": int(self.min_serving[h])}
        self.log.write("/fleet/serving", SERVING_SCHEMA, rec, t_ns)

    def shadow_battery(self, i: int, rec: dict[str, Any], t_ns: int) -> None:
        """The energy shadow's state (``TWIN_BATTERY``) on ``/uav<i>/twin/battery``."""
        self.log.write(f"/uav{i}/{SHADOW_TOPIC}", SHADOW_SCHEMA, rec, t_ns)

    def retry(self, lk: gcs.Link, what: str) -> None:
        """A protocol retry on a link (its ``on_retry``): on ``/events`` and ``/executor/retries``."""
        t_ns = self.clock.now_ns()
        self.log.event(LOG_INFO, f"uav{lk.index}: retry: {what}", t_ns)
        self.log.write(
            "/executor/retries",
            RETRY_SCHEMA,
            {"uav": lk.index, "what": what, "retries": lk.retries, "wall_s": round(time.monotonic(), 3)},
            t_ns,
        )
