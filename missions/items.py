"""A plan's day per UAV as steps (:class:`Leg`), and the mission item they become (:class:`MissionItem`).

For UAV ``i``, every hour whose action or position changes becomes::

    wait    until the hour begins, where the UAV is
    serve:  take off to the serving level (from the ground), then go to the hour's P2 position
    charge: take off (from the ground) or go straight up/down to the charging level
    land:   land where the UAV is

Hours that keep the same action (and, serving, the same position) add nothing.  Each autopilot's
dialect (:mod:`missions.dialects`) turns the steps into MAVLink mission items: which command waits
for the hour, in which frame, whether seq 0 is the home.  East/north metres become lat/lon with
pymap3d's ENU local tangent plane at the plan's origin (WGS-84).

Every item carries its expectation (hour, action, when it should be reached) for the executor.
Parameters are stored as float32-exact values.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Any

import pymap3d

from uav_twin.twin.model import physics
from uav_twin.twin.model.physics import CHARGE, GROUND, SERVE
from uav_twin.twin.model.scenario import Scenario

# MAVLink enum values (common.xml), kept literal so this module needs no pymavlink import.
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_NAV_DELAY = 93
MAV_MISSION_TYPE_MISSION = 0

COMMAND_NAMES = {
    MAV_CMD_NAV_WAYPOINT: "NAV_WAYPOINT",
    MAV_CMD_NAV_LOITER_TIME: "NAV_LOITER_TIME",
    MAV_CMD_NAV_LAND: "NAV_LAND",
    MAV_CMD_NAV_TAKEOFF: "NAV_TAKEOFF",
    MAV_CMD_NAV_DELAY: "NAV_DELAY",
}
HOME, WAIT, MOVE = "home", "wait", "move"  # MissionItem.kind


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
    kind: str = field(default=MOVE, compare=False)  # HOME (the vehicle's home slot), WAIT or MOVE

    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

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
            "params": [None if math.isnan(v) else v for v in self.params()],
            "x": self.x,
            "y": self.y,
            "z": self.z,
            "hour": self.hour,
            "action": self.action,
            "expect_s": None if not math.isfinite(self.expect_s) else self.expect_s,  # exact, as live
            "kind": self.kind,
            "frame": self.frame,
        }


def item_from_dict(d: dict[str, Any]) -> MissionItem:
    """The inverse of :meth:`MissionItem.to_dict` (a mission logged in an MCAP header)."""
    p = [math.nan if v is None else float(v) for v in d["params"]]
    e = d.get("expect_s")
    return MissionItem(
        seq=int(d["seq"]),
        command=int(d["command"]),
        param1=p[0],
        param2=p[1],
        param3=p[2],
        param4=p[3],
        x=int(d["x"]),
        y=int(d["y"]),
        z=float(d["z"]),
        frame=int(d.get("frame", MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)),
        hour=int(d["hour"]),
        action=int(d["action"]),
        expect_s=math.inf if e is None else float(e),
        kind=str(d.get("kind", MOVE)),
    )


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


@dataclass(frozen=True)
class Leg:
    """One step of a UAV's day, before any autopilot's dialect turns it into mission items.

    ``kind``: "wait" (until ``expect_s``, the hour's start, where the UAV is), "takeoff" (from the
    ground straight up to ``alt``), "goto" (to ``x, y`` at ``alt``) or "land" (where the UAV is).
    ``expect_s``: simulated seconds since 00:00 when it should be done (inf: before the flown window
    begins, as soon as it can).  ``air``: the UAV is in the air when the step begins."""

    kind: str
    hour: int
    action: int
    x: float
    y: float
    alt: float
    expect_s: float
    air: bool
    relanding: bool = False  # a take-off after a landing inside the same mission


def uav_legs(
    plan: Any, uav: int, first_hour: int = 0, end_hour: int | None = None, start_s: float = math.inf
) -> list[Leg]:
    """The steps of UAV ``uav`` for hours ``first_hour`` .. ``end_hour`` - 1 of the plan.

    A window that starts later than 00:00 starts from the plan's state at ``first_hour``: first the
    steps that bring the UAV there from the ground at its home, at once from ``start_s`` (simulated s
    since 00:00; inf: when it can), then the hours.  Every midnight of a multi-day plan has a wait,
    so that no wait spans more than a day (an autopilot that waits for a time of day waits for its
    next occurrence)."""
    s: Scenario = plan.scenario
    end = plan.n_hours if end_hour is None else end_hour
    heights = s.heights
    x, y = home_xy(s, uav)
    legs: list[Leg] = []
    landed = False
    prev, prev_pos = GROUND, None
    if first_hour > 0:
        h0 = first_hour - 1
        prev = int(plan.schedule[h0][uav])
        prev_pos = plan.serving_position(h0, uav) if prev == SERVE else None
        if prev != GROUND:
            t_up = start_s + float(physics.transit_time(s, GROUND, prev))
            legs.append(Leg("takeoff", h0, prev, x, y, heights[prev], t_up, False))
            if prev_pos is not None:
                t_at = t_up + math.hypot(prev_pos[0] - x, prev_pos[1] - y) / s.airframe.v_lv
                legs.append(Leg("goto", h0, prev, *prev_pos, heights[prev], t_at, True))
                x, y = prev_pos
    for hour in range(first_hour, end):
        action = int(plan.schedule[hour][uav])
        pos = plan.serving_position(hour, uav) if action == SERVE else None
        t0 = hour * physics.SECONDS_PER_HOUR
        air = prev != GROUND
        if action == prev and (action != SERVE or pos == prev_pos):
            if hour % 24 == 0 and hour > first_hour:  # midnight: no wait spans a day (time-of-day waits)
                legs.append(Leg("wait", hour, action, x, y, heights[prev], t0, air))
            continue
        legs.append(Leg("wait", hour, action, x, y, heights[prev], t0, air))
        vert_s = float(physics.transit_time(s, prev, action))
        if action == SERVE:
            if not air:
                legs.append(Leg("takeoff", hour, action, x, y, heights[SERVE], t0 + vert_s, False, landed))
            assert pos is not None
            horiz_s = math.hypot(pos[0] - x, pos[1] - y) / s.airframe.v_lv
            legs.append(Leg("goto", hour, action, *pos, heights[SERVE], t0 + vert_s + horiz_s, True))
            x, y = pos
        elif action == CHARGE:
            kind = "goto" if air else "takeoff"
            legs.append(Leg(kind, hour, action, x, y, heights[CHARGE], t0 + vert_s, air, landed and not air))
        else:
            legs.append(Leg("land", hour, action, x, y, heights[GROUND], t0 + vert_s, True))
            landed = True
        prev, prev_pos = action, pos
    return legs


def level_of_alt(scenario: Scenario, rel_alt_m: float, tol_m: float = 5.0) -> int:
    """The level (0/1/2) at altitude ``rel_alt_m`` above home, or -1 when between levels."""
    for lv, h in enumerate(scenario.heights):
        if abs(rel_alt_m - h) <= tol_m:
            return lv
    return -1
