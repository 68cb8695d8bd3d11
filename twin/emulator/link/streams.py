"""When each telemetry stream of one vehicle is due: :class:`StreamScheduler`.

Stream intervals are in *simulated* seconds: each stream samples on a grid aligned to multiples of
its interval (10 s by default, 1 s while the vehicle changes altitude, 60 s on the ground but
SYSTEM_TIME; GPS_RAW_INT and EKF_STATUS_REPORT only when asked for), the hourly streams also at every
whole simulated hour, and SET_MESSAGE_INTERVAL overrides the default per stream.  The frames of a
sample are :class:`twin.emulator.link.telemetry.Telemetry`'s.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from uav_twin.twin.emulator.link.messages import EKF_STATUS_REPORT
from uav_twin.twin.emulator.link.telemetry import Telemetry
from uav_twin.twin.emulator.vehicle import ACCEPTED, DENIED, UNSUPPORTED, Vehicle

M = mavlink
DEFAULT_INTERVAL_S = 10.0  # simulated
VERTICAL_INTERVAL_S = 1.0  # simulated, while changing level
GROUND_INTERVAL_S = 60.0  # simulated, on the ground (the battery drains at P_static alone); not SYSTEM_TIME
MIN_INTERVAL_S = 0.01  # simulated; faster requests are clamped
#: streams off until a ground station asks for them (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE)
_ASKED_ONLY = {M.MAVLINK_MSG_ID_GPS_RAW_INT, EKF_STATUS_REPORT}
# streams sampled at every whole simulated hour too (exact end-of-hour battery for executors)
_HOURLY = {
    M.MAVLINK_MSG_ID_SYSTEM_TIME,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    M.MAVLINK_MSG_ID_BATTERY_STATUS,
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
}


#: ArduPilot's stream groups (REQUEST_DATA_STREAM.req_stream_id) -> the twin's streams in each
#: (ArduCopter's GCS_Mavlink.cpp: STREAM_EXTENDED_STATUS, STREAM_POSITION, STREAM_EXTRA1, STREAM_EXTRA3)
DATA_STREAMS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_MISSION_CURRENT,
        M.MAVLINK_MSG_ID_GPS_RAW_INT,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA3: (
        M.MAVLINK_MSG_ID_SYSTEM_TIME,
        M.MAVLINK_MSG_ID_BATTERY_STATUS,
        EKF_STATUS_REPORT,
    ),
}


class StreamScheduler:
    """When each stream of one vehicle is due, in simulated seconds since 00:00 UTC."""

    def __init__(self, vehicle: Vehicle, telemetry: Telemetry):
        self.v = vehicle
        self.telemetry = telemetry
        self.override: dict[int, float] = {}  # msgid -> interval s (inf = off)
        self.due: dict[int, float] = dict.fromkeys(telemetry.streams, 0.0)  # msgid -> next sample, s
        self.next_due = 0.0  # the earliest of ``due``

    def interval(self, msgid: int) -> float:
        """Stream ``msgid``'s interval, simulated s (inf: off)."""
        iv = self.override.get(msgid)
        if iv is not None:
            return iv
        if msgid in _ASKED_ONLY:
            return math.inf
        v = self.v
        if v.vertical:
            return VERTICAL_INTERVAL_S
        if v.alt <= 1e-6 and msgid != M.MAVLINK_MSG_ID_SYSTEM_TIME:  # the clock keeps its 10 s
            return GROUND_INTERVAL_S
        return DEFAULT_INTERVAL_S

    def regrid(self, t: float) -> None:
        """A vertical move started or ended at ``t``: default-rate streams sample now."""
        for msgid in self.due:
            if msgid not in self.override and msgid not in _ASKED_ONLY:
                self.due[msgid] = min(self.due[msgid], t)
        self.next_due = min(self.due.values())

    def sample(self, t: float) -> list[bytes]:
        """The frames of every stream due at (or before) simulated ``t``; each is scheduled on."""
        frames: list[bytes] = []
        eps = 1e-9
        for msgid, due in self.due.items():
            if due <= t + eps:
                frames.extend(self.telemetry.stream(msgid))
                iv = self.interval(msgid)
                nxt = (math.floor(t / iv + 1e-9) + 1.0) * iv if math.isfinite(iv) else math.inf
                if msgid in _HOURLY:  # also exactly at every whole hour, whatever the interval
                    nxt = min(nxt, (math.floor(t / 3600.0 + 1e-9) + 1.0) * 3600.0)
                self.due[msgid] = nxt
        self.next_due = min(self.due.values())
        return frames

    def set_interval(self, msgid: int, interval_us: float) -> int:
        """SET_MESSAGE_INTERVAL: ``interval_us`` simulated µs, 0 = default, < 0 = off; MAV_RESULT."""
        if msgid not in self.due:
            return UNSUPPORTED if msgid != M.MAVLINK_MSG_ID_HEARTBEAT else ACCEPTED
        if not math.isfinite(interval_us):
            return DENIED
        if interval_us == 0:
            self.override.pop(msgid, None)
        elif interval_us < 0:
            self.override[msgid] = math.inf
        else:
            self.override[msgid] = max(MIN_INTERVAL_S, interval_us / 1e6)
        iv = self.interval(msgid)
        t = self.v.t
        self.due[msgid] = (math.floor(t / iv) + 1.0) * iv if math.isfinite(iv) else math.inf
        self.next_due = min(self.due.values())
        return ACCEPTED

    def request_data_stream(self, stream_id: int, rate_hz: float, start: bool) -> None:
        """REQUEST_DATA_STREAM (ArduPilot): every stream of group ``stream_id`` (MAV_DATA_STREAM_ALL:
        of every group) at ``rate_hz`` per simulated s; ``start`` False or a rate of 0: off."""
        groups = (
            DATA_STREAMS.values() if stream_id == M.MAV_DATA_STREAM_ALL else [DATA_STREAMS.get(stream_id, ())]
        )
        interval_us = 1e6 / rate_hz if start and rate_hz > 0 else -1.0
        for msgid in (m for group in groups for m in group):
            if msgid in self.due:
                self.set_interval(msgid, interval_us)

    def interval_us(self, msgid: int) -> int:
        """MESSAGE_INTERVAL's value for stream ``msgid``: simulated µs, -1 = off."""
        iv = self.interval(msgid)
        return -1 if not math.isfinite(iv) else int(iv * 1e6)
