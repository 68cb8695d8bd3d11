"""What the vehicle's mission executor speaks: the MAVLink values it uses (commands, landed and
mission states, results, severities), :class:`MissionItem`, the motion queue's :class:`Op`, and the
time arithmetic of waits (:func:`utc_wait_s`, ArduPilot's time-of-day NAV_DELAY)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

# MAV_CMD values the mission executor supports
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_DELAY = 93
DO_CHANGE_SPEED = 178
SUPPORTED_MISSION_COMMANDS = frozenset(
    {
        NAV_WAYPOINT,
        NAV_LOITER_UNLIM,
        NAV_LOITER_TIME,
        NAV_RETURN_TO_LAUNCH,
        NAV_LAND,
        NAV_TAKEOFF,
        NAV_DELAY,
        DO_CHANGE_SPEED,
    }
)
POSITION_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM)

# MAV_LANDED_STATE
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4
# MISSION_STATE
MS_NO_MISSION, MS_NOT_STARTED, MS_ACTIVE, MS_PAUSED, MS_COMPLETE = 1, 2, 3, 4, 5
# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_SEVERITY
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6


@dataclass
class MissionItem:
    """One mission item as uploaded (raw MAVLink fields) plus its local target.

    ``local`` is the (x, y) target in the ENU frame, or None for lat = lon = 0 ("here").
    ``z`` is metres above home/ground (frames are normalised at upload).
    """

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0
    local: tuple[float, float] | None = None
    rel_alt: float = 0.0


class Op:
    """One operation of the motion queue: ``vert`` (to altitude ``a`` at speed ``b``, 0: the
    vehicle's climb or descent speed), ``level`` (to ``a``, ``b``), ``wait`` (until ``b``, or the time
    ``fn`` gives when it begins) or ``call`` (run ``fn``)."""

    __slots__ = ("a", "b", "fn", "kind", "started", "tag")

    def __init__(self, kind: str, a: float = 0.0, b: float = 0.0, fn: Callable | None = None, tag: str = ""):
        self.kind = kind
        self.a = a
        self.b = b
        self.fn = fn
        self.started = False
        self.tag = tag


def hms(t: float) -> str:
    """Simulated seconds as hh:mm:ss.sss."""
    t = max(0.0, t)
    h = int(t // 3600)
    m = int(t % 3600 // 60)
    return f"{h:02d}:{m:02d}:{t % 60:06.3f}"


def delay_field(v: Any) -> int:
    """A NAV_DELAY hour / minute / second as ArduPilot stores it (truncated; NaN: -1, don't care)."""
    return int(v) if math.isfinite(v) else -1


def utc_wait_s(tod_s: float, hour: int, minute: int, sec: int) -> float:
    """Seconds from time of day ``tod_s`` to ``hour:minute:sec`` (-1: don't care), as ArduPilot's
    AP_RTC::get_time_utc computes it (with ms = 0): fields below the largest one given count as
    given (-1 included), and a target already passed is the next one (next second, minute, hour
    or day)."""
    cur = (int(tod_s // 3600), int(tod_s % 3600 // 60), int(tod_s % 60))
    largest = 4 if hour != -1 else 3 if minute != -1 else 2 if sec != -1 else 1
    total_ms = -(tod_s - math.floor(tod_s)) * 1000.0  # ms = 0 minus the current ms
    wraps = {1: 1000.0, 2: 60_000.0, 3: 3_600_000.0, 4: 86_400_000.0}
    units = ((2, sec, cur[2], 1000.0), (3, minute, cur[1], 60_000.0), (4, hour, cur[0], 3_600_000.0))
    if largest == 1:
        return (total_ms + (wraps[1] if total_ms < 0 else 0.0)) / 1000.0
    for level, want, now, unit in units:
        total_ms += (want - now) * unit
        if level == largest:
            break
    if total_ms < 0:
        total_ms += wraps[largest]
    return total_ms / 1000.0
