"""Plan -> one MAVLink mission per UAV (MISSION_ITEM_INT, ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT``).

For UAV ``i`` the day becomes, for every hour whose action or position changes::

    NAV_DELAY  (param1 = -1, param2/3/4 = hh/mm/ss of simulated UTC: wait for the hour)
    serve:  NAV_TAKEOFF to the serving level (from the ground), then
            NAV_WAYPOINT to the hour's P2 position at the serving level
    charge: NAV_TAKEOFF (from the ground) or NAV_WAYPOINT straight up/down to the charging level
    land:   NAV_LAND where the UAV is

Hours that keep the same action (and, serving, the same position) add nothing.  East/north
metres become lat/lon with pymap3d's ENU local tangent plane at the plan's origin (WGS-84).

Every item carries its expectation (hour, action, when it should be reached) for the executor.
Parameters are stored as float32-exact values so a read-back compares bit for bit.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Any

import pymap3d

from uav_twin.twin import physics
from uav_twin.twin.physics import CHARGE, GROUND, SERVE
from uav_twin.twin.scenario import Scenario

# MAVLink enum values (common.xml), kept literal so this module needs no pymavlink import.
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_NAV_DELAY = 93
MAV_MISSION_TYPE_MISSION = 0

COMMAND_NAMES = {
    MAV_CMD_NAV_WAYPOINT: "NAV_WAYPOINT",
    MAV_CMD_NAV_LAND: "NAV_LAND",
    MAV_CMD_NAV_TAKEOFF: "NAV_TAKEOFF",
    MAV_CMD_NAV_DELAY: "NAV_DELAY",
}


def f32(v: float) -> float:
    """``v`` rounded to the nearest float32 (what a MISSION_ITEM_INT param carries)."""
    return struct.unpack("<f", struct.pack("<f", float(v)))[0]


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT.  ``x``/``y`` are lat/lon in degE7, ``z`` altitude above home, m."""

    seq: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    frame: int = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    current: int = 0
    autocontinue: int = 1
    mission_type: int = MAV_MISSION_TYPE_MISSION
    # executor-side expectation, not sent
    hour: int = field(default=-1, compare=False)
    action: int = field(default=-1, compare=False)
    expect_s: float = field(default=math.nan, compare=False)  # sim s since 00:00 when it should be reached

    def key(self) -> tuple:
        """What must survive an upload / download round trip (``current`` reflects state: ignored)."""
        return (
            self.seq,
            self.frame,
            self.command,
            self.autocontinue,
            f32(self.param1),
            f32(self.param2),
            f32(self.param3),
            f32(self.param4),
            int(self.x),
            int(self.y),
            f32(self.z),
            self.mission_type,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "seq": self.seq,
            "command": self.command,
            "name": COMMAND_NAMES.get(self.command, str(self.command)),
            "params": [self.param1, self.param2, self.param3, self.param4],
            "x": self.x,
            "y": self.y,
            "z": self.z,
            "hour": self.hour,
            "action": self.action,
            "expect_s": None if math.isnan(self.expect_s) else round(self.expect_s, 3),
        }


def home_xy(scenario: Scenario, uav: int) -> tuple[float, float]:
    """Home of UAV ``uav``: on a line east of the origin, ``site.home_spacing_m`` apart, m."""
    return scenario.home_xy(uav)


def enu_to_latlon_e7(x: float, y: float, origin: tuple[float, float, float]) -> tuple[int, int]:
    """East/north metres of the origin -> (lat, lon) in degE7 on the local tangent plane."""
    lat, lon, _ = pymap3d.enu2geodetic(x, y, 0.0, origin[0], origin[1], origin[2])
    return round(float(lat) * 1e7), round(float(lon) * 1e7)


def latlon_e7_to_enu(lat_e7: int, lon_e7: int, origin: tuple[float, float, float]) -> tuple[float, float]:
    """Inverse of :func:`enu_to_latlon_e7`, m east/north (altitude ignored)."""
    e, n, _ = pymap3d.geodetic2enu(lat_e7 / 1e7, lon_e7 / 1e7, origin[2], origin[0], origin[1], origin[2])
    return float(e), float(n)


def uav_mission(plan: Any, uav: int) -> list[MissionItem]:
    """The day of UAV ``uav`` (index into the plan's fleet) as a list of mission items."""
    s: Scenario = plan.scenario
    heights = s.heights
    origin = plan.origin
    x, y = home_xy(s, uav)
    prev_action = GROUND
    prev_pos: tuple[float, float] | None = None
    items: list[MissionItem] = []

    def add(cmd: int, hour: int, action: int, expect_s: float, alt: float, pos, p=(0.0, 0.0, 0.0, 0.0)):
        lat, lon = enu_to_latlon_e7(pos[0], pos[1], origin)
        items.append(
            MissionItem(
                seq=len(items),
                command=cmd,
                param1=f32(p[0]),
                param2=f32(p[1]),
                param3=f32(p[2]),
                param4=f32(p[3]),
                x=lat,
                y=lon,
                z=f32(alt),
                current=1 if not items else 0,
                hour=hour,
                action=action,
                expect_s=expect_s,
            )
        )

    for hour in range(plan.n_hours):
        action = int(plan.schedule[hour][uav])
        pos = plan.serving_position(hour, uav) if action == SERVE else None
        if action == prev_action and (action != SERVE or pos == prev_pos):
            continue
        t0 = hour * physics.SECONDS_PER_HOUR
        # the hour boundary: hh:mm:ss of simulated UTC (hour < 24, the day's own date)
        add(MAV_CMD_NAV_DELAY, hour, action, t0, heights[prev_action], (x, y), (-1.0, hour, 0.0, 0.0))
        vert_s = float(physics.transit_time(s, prev_action, action))
        if action == SERVE:
            if prev_action == GROUND:
                add(MAV_CMD_NAV_TAKEOFF, hour, action, t0 + vert_s, heights[SERVE], (x, y))
            assert pos is not None
            horiz_s = math.hypot(pos[0] - x, pos[1] - y) / s.airframe.v_lv
            add(MAV_CMD_NAV_WAYPOINT, hour, action, t0 + vert_s + horiz_s, heights[SERVE], pos)
            x, y = pos
        elif action == CHARGE:
            cmd = MAV_CMD_NAV_TAKEOFF if prev_action == GROUND else MAV_CMD_NAV_WAYPOINT
            add(cmd, hour, action, t0 + vert_s, heights[CHARGE], (x, y))
        else:
            add(MAV_CMD_NAV_LAND, hour, action, t0 + vert_s, heights[GROUND], (x, y))
        prev_action, prev_pos = action, pos
    return items


def plan_missions(plan: Any) -> list[list[MissionItem]]:
    """One mission per UAV of the plan's fleet."""
    return [uav_mission(plan, i) for i in range(plan.n_uavs)]


def expected_levels(plan: Any, uav: int) -> list[int]:
    """Per hour, the level (0/1/2) UAV ``uav`` should hold once its move of the hour is done."""
    return [int(plan.schedule[h][uav]) for h in range(plan.n_hours)]


def level_of_alt(scenario: Scenario, rel_alt_m: float, tol_m: float = 5.0) -> int:
    """The level (0/1/2) at altitude ``rel_alt_m`` above home, or -1 when between levels."""
    for lv, h in enumerate(scenario.heights):
        if abs(rel_alt_m - h) <= tol_m:
            return lv
    return -1
