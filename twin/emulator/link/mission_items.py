"""MISSION_ITEM(_INT) -> :class:`~twin.emulator.vehicle.MissionItem` for one vehicle: the item's global
frame (relative, terrain or AMSL altitude) to its local ENU target, its parameters checked, what the
vehicle cannot fly refused with the MISSION_ACK result the mission spec names; fence and rally items as
sent; ArduPilot's seq 0 as the home."""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from uav_twin.twin.emulator.link.telemetry import Telemetry
from uav_twin.twin.emulator.vehicle import (
    DO_CHANGE_SPEED,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    SUPPORTED_MISSION_COMMANDS,
    MissionItem,
    Vehicle,
)
from uav_twin.twin.model.geo import LocalFrame

M = mavlink
FENCE, RALLY = M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
#: the commands each stored mission type takes (fence: polygon and circle vertices, return point)
_GEO_COMMANDS = {FENCE: frozenset(range(5000, 5005)), RALLY: frozenset({5100})}
_POSITION_COMMANDS = {NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF}
#: frames whose z is metres above the ground
REL_FRAMES = {
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}
_AMSL_FRAMES = {M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT}
#: float frames of a legacy MISSION_ITEM -> their _INT twins (stored items keep the _INT frame)
INT_FRAME = {M.MAV_FRAME_GLOBAL: M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT: 6, 10: 11}


class ItemDecoder:
    """The items one vehicle takes: its personality, home, site ground and local frame."""

    def __init__(self, vehicle: Vehicle, telemetry: Telemetry, frame: LocalFrame):
        self.v = vehicle
        self.telemetry = telemetry
        self.geo = frame
        self.ground_amsl = vehicle.s.site.origin_alt  # m AMSL of the flat ground

    def item(self, msg: Any, is_int: bool) -> tuple[MissionItem | None, int]:
        """MISSION_ITEM(_INT) -> (MissionItem, MAV_MISSION_ACCEPTED), or (None, the refusal)."""
        cmd = msg.command
        p = self.v.p
        if p.home_slot and msg.seq == 0:
            return self.home(msg), M.MAV_MISSION_ACCEPTED  # whatever comes: the home
        if cmd not in SUPPORTED_MISSION_COMMANDS:
            return None, M.MAV_MISSION_UNSUPPORTED
        if cmd == NAV_DELAY and p.delay_frames is not None and msg.frame not in p.delay_frames:
            return None, M.MAV_MISSION_UNSUPPORTED
        frame = msg.frame
        if is_int:
            xi, yi = int(msg.x), int(msg.y)
        else:
            if not (math.isfinite(msg.x) and math.isfinite(msg.y)):
                return None, M.MAV_MISSION_INVALID_PARAM5_X
            xi, yi = round(msg.x * 1e7), round(msg.y * 1e7)
            frame = INT_FRAME.get(frame, frame)
        z = float(msg.z)
        rel, local = 0.0, None
        if cmd in _POSITION_COMMANDS:
            err, rel, local = self._target(cmd, frame, xi, yi, z)
        else:
            err = _check_params(msg, cmd)
        if err != M.MAV_MISSION_ACCEPTED:
            return None, err
        item = MissionItem(
            seq=msg.seq,
            frame=frame,
            command=cmd,
            current=msg.current,
            autocontinue=msg.autocontinue,
            param1=msg.param1,
            param2=msg.param2,
            param3=msg.param3,
            param4=msg.param4,
            x=xi,
            y=yi,
            z=z,
            mission_type=getattr(msg, "mission_type", 0),
            local=local,
            rel_alt=rel,
        )
        return item, M.MAV_MISSION_ACCEPTED

    def geo_item(self, msg: Any, is_int: bool) -> tuple[MissionItem | None, int]:
        """A fence or rally MISSION_ITEM(_INT), stored as sent (lat, lon degE7): (item, ACCEPTED) or
        (None, UNSUPPORTED) for a command its mission type does not take."""
        mt = getattr(msg, "mission_type", 0)
        if msg.command not in _GEO_COMMANDS[mt]:
            return None, M.MAV_MISSION_UNSUPPORTED
        if is_int:
            frame, xi, yi = msg.frame, int(msg.x), int(msg.y)
        else:
            if not (math.isfinite(msg.x) and math.isfinite(msg.y)):
                return None, M.MAV_MISSION_INVALID_PARAM5_X
            frame, xi, yi = INT_FRAME.get(msg.frame, msg.frame), round(msg.x * 1e7), round(msg.y * 1e7)
        item = MissionItem(
            seq=msg.seq, frame=frame, command=msg.command, current=0, autocontinue=msg.autocontinue,
            param1=msg.param1, param2=msg.param2, param3=msg.param3, param4=msg.param4,
            x=xi, y=yi, z=float(msg.z), mission_type=mt, local=None, rel_alt=float(msg.z),
        )  # fmt: skip
        return item, M.MAV_MISSION_ACCEPTED

    def home(self, msg: Any) -> MissionItem:
        """ArduPilot's seq 0: the home (NAV_WAYPOINT, frame GLOBAL, home lat/lon, AMSL altitude)."""
        pos = self.telemetry.position
        return MissionItem(
            seq=0, frame=M.MAV_FRAME_GLOBAL, command=NAV_WAYPOINT, current=0, autocontinue=1,
            param1=0.0, param2=0.0, param3=0.0, param4=0.0, x=pos.home_lat_e7, y=pos.home_lon_e7,
            z=float(self.ground_amsl), mission_type=getattr(msg, "mission_type", 0), local=self.v.home,
        )  # fmt: skip

    def _target(
        self, cmd: int, frame: int, xi: int, yi: int, z: float
    ) -> tuple[int, float, tuple[float, float] | None]:
        """(MAV_MISSION_RESULT, altitude m above the ground, local ENU target m or None = here) of
        a position item at lat ``xi``, lon ``yi`` (degE7) and ``z`` (m, per ``frame``)."""
        if frame in REL_FRAMES:
            rel = z
        elif frame in _AMSL_FRAMES:
            rel = z - self.ground_amsl
        else:
            return M.MAV_MISSION_UNSUPPORTED_FRAME, 0.0, None
        if not math.isfinite(z) or (rel < 0.0 and cmd != NAV_LAND):
            return M.MAV_MISSION_INVALID_PARAM7, 0.0, None
        if abs(xi) > 900_000_000:
            return M.MAV_MISSION_INVALID_PARAM5_X, 0.0, None
        if abs(yi) > 1_800_000_000:
            return M.MAV_MISSION_INVALID_PARAM6_Y, 0.0, None
        local = None
        if xi != 0 or yi != 0:
            local = self.geo.to_local(xi / 1e7, yi / 1e7, max(rel, 0.0))
        return M.MAV_MISSION_ACCEPTED, rel, local


def _dont_care(x: float) -> bool:
    """A NAV_DELAY hour / minute / second that does not count: -1 (or NaN)."""
    return x == -1.0 or math.isnan(x)


def _check_params(msg: Any, cmd: int) -> int:
    """MAV_MISSION_RESULT of the parameters of a NAV_DELAY or DO_CHANGE_SPEED item (others pass)."""
    if cmd == NAV_DELAY:
        if not math.isfinite(msg.param1):
            return M.MAV_MISSION_INVALID_PARAM1
        if msg.param1 < 0:  # wait until param2:param3:param4 (h:m:s UTC; -1: any)
            for x, hi, err in (
                (msg.param2, 24, M.MAV_MISSION_INVALID_PARAM2),
                (msg.param3, 60, M.MAV_MISSION_INVALID_PARAM3),
                (msg.param4, 60, M.MAV_MISSION_INVALID_PARAM4),
            ):
                if not (_dont_care(x) or 0 <= x < hi):
                    return err
    elif cmd == DO_CHANGE_SPEED:
        if msg.param1 not in (0.0, 1.0, 2.0, 3.0):
            return M.MAV_MISSION_INVALID_PARAM1
        if not math.isfinite(msg.param2):
            return M.MAV_MISSION_INVALID_PARAM2
    return M.MAV_MISSION_ACCEPTED
