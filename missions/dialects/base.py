"""What differs between autopilots, as one table per autopilot (:class:`Dialect`).

The executor never asks "is this PX4?": it asks the vehicle's dialect, chosen from HEARTBEAT.autopilot
(:func:`missions.dialects.dialect_for`), how the plan becomes mission items, how a vehicle is started,
which parameters it needs and how its mission reads back.  Every entry of a dialect was observed on the
autopilot's SITL build (``docs/autopilots.md`` lists each with where it was seen).
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uav_twin.missions.clocks import BOOT as BOOT  # which of a vehicle's clocks runs on simulated time
from uav_twin.missions.clocks import UTC as UTC
from uav_twin.missions.items import (
    HOME,
    MAV_CMD_NAV_DELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MOVE,
    WAIT,
    Leg,
    MissionItem,
    enu_to_latlon_e7,
    f32,
)
from uav_twin.twin.emulator.personality import Timing
from uav_twin.twin.model.scenario import Scenario

M = mavlink
TIME_OF_DAY, SECONDS = "time_of_day", "seconds"  # how a NAV_DELAY waits for an hour
NO_OVERHEAD = Timing(spinup_s=0.0, move_s=0.0, land_start_s=0.0, land_complete_s=0.0)


@dataclass(frozen=True)
class Param:
    """A parameter the executor sets before flying, its value from the scenario, and its type."""

    name: str
    value: float
    ptype: int = M.MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True)
class Dialect:
    """One autopilot's differences, each a field."""

    name: str  # "px4" | "ardupilot"
    autopilot: int  # HEARTBEAT.autopilot (MAV_AUTOPILOT)
    #: seq 0 is the vehicle's home, whatever is sent there: the day's items start at seq 1
    home_slot: bool
    #: a NAV_DELAY waits for the hour by the vehicle's UTC (time of day), or for a number of seconds
    wait: str
    wait_frame: int  # the frame a NAV_DELAY is accepted in
    air_wait: int  # the command that waits in the air holding position and altitude
    #: the command that takes off again after a landing inside the mission
    retakeoff: int
    clock: str  # UTC: SYSTEM_TIME's UTC runs on simulated time; BOOT: only time_boot_ms does
    #: at each hour the executor ends a wait that is still under way (MISSION_SET_CURRENT), by the
    #: vehicle's own clock: the seconds of a wait are planned, the moves before it may take longer
    gate_hours: bool
    #: MISSION_START does not arm: the vehicle is put in ``arm_mode`` and armed first
    arm_first: bool
    arm_mode: tuple[float, float, float] | None  # DO_SET_MODE params (base mode, custom main, sub)
    start_last_item: bool  # MISSION_START param2 is the last item (else 0: first/last are refused)
    param_bytewise: bool  # integer parameters travel bit for bit in PARAM_VALUE's float
    params: Callable[[Scenario], tuple[Param, ...]]  # set in this order, then read back, before flying
    #: frame sent -> frame read back (the same meaning); NaN parameters read back as 0
    readback_frames: dict[int, int] = field(default_factory=dict)
    nan_reads_zero: bool = True
    #: (command, parameter 1..4) -> the value it reads back as, whatever was sent
    readback_params: dict[tuple[int, int], float] = field(default_factory=dict)
    mode_name: Callable[[int], str] = str  # HEARTBEAT.custom_mode -> the autopilot's mode name
    hold_mode: tuple[float, float, float] | None = None  # DO_SET_MODE params: hold where you are
    #: telemetry the executor asks for (message id, Hz of simulated time; <= 0: off)
    streams: tuple[tuple[int, float], ...] = ()
    #: telemetry asked for at once, to tell when the vehicle may fly (:attr:`ready`) and its time
    ready_streams: tuple[tuple[int, float], ...] = ()
    ready: Callable[[dict], bool] = lambda _state: True  # from the latest telemetry, may it fly?
    #: what its moves take beyond distance / speed: added to the items' expected reach times
    timing: Timing = NO_OVERHEAD
    takeoff_ramp_s: float = 0.0  # the take-off ramp the executor sets (PX4's MPC_TKO_RAMP_T), s

    def render(
        self,
        legs: list[Leg],
        origin: tuple[float, float, float],
        home: tuple[float, float],
        start_s: float = 0.0,
        utc_offset_s: float = 0.0,
    ) -> list[MissionItem]:
        """The mission items of one UAV's ``legs`` on this autopilot.

        ``start_s``: when (simulated s since 00:00 of the plan's day) the mission starts, from which a
        wait for a number of seconds counts; ``utc_offset_s``: the vehicle's UTC minus the plan's (a
        wait for the time of day waits for the hour on the vehicle's clock)."""
        items: list[MissionItem] = []
        if not legs:
            return items  # a UAV on the ground all day has no mission

        def add(cmd: int, leg: Leg, x: Any, y: Any, alt: float, p: tuple, frame: int, kind: str) -> None:
            lat, lon = (0, 0) if x is None else enu_to_latlon_e7(x, y, origin)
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
                    frame=frame,
                    current=0,
                    hour=leg.hour,
                    action=leg.action,
                    expect_s=leg.expect_s,
                    kind=kind,
                )
            )

        if self.home_slot:  # a placeholder: the vehicle puts its home there
            add(MAV_CMD_NAV_WAYPOINT, Leg(HOME, -1, -1, *home, 0.0, math.inf, False), *home, 0.0,
                (0.0, 0.0, 0.0, 0.0), MAV_FRAME_GLOBAL, HOME)  # fmt: skip
            items[0] = dataclasses.replace(items[0], z=f32(origin[2]))
        t_prev = start_s
        rel = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        late = 0.0  # what this autopilot's moves since the last wait take beyond the plan's, s
        for leg in legs:
            if leg.kind == WAIT:
                late = 0.0
                self._wait(add, leg, t_prev, utc_offset_s)
            else:
                since = math.inf if leg.relanding else t_prev - start_s  # nan: starts when it can
                late += self.extra_s(leg.kind, 0.0 if math.isnan(since) else since)
                leg = dataclasses.replace(leg, expect_s=leg.expect_s + late)
                add(self._move_command(leg), leg, leg.x, leg.y, leg.alt, (0.0,) * 4, rel, MOVE)
            t_prev = leg.expect_s  # a wait for seconds counts from the expected end of the move before it
        first = 1 if self.home_slot else 0  # the item the mission starts from
        if len(items) > first:
            items[first] = dataclasses.replace(items[first], current=1)
        return items

    def extra_s(self, kind: str, since_start_s: float = 0.0) -> float:
        """What a move of ``kind`` takes on this autopilot beyond distance / speed, s
        (:meth:`Timing.extra_s` with the take-off ramp the executor sets); a take-off
        ``since_start_s`` s after the mission's start, when the vehicle was armed (inf: armed long
        before, as after a landing inside the mission)."""
        return self.timing.extra_s(kind, self.takeoff_ramp_s, since_start_s)

    def _move_command(self, leg: Leg) -> int:
        """The MAV_CMD that flies a move ``leg`` (take-off, go to, land)."""
        if leg.kind == "takeoff":
            return self.retakeoff if leg.relanding else MAV_CMD_NAV_TAKEOFF
        return MAV_CMD_NAV_WAYPOINT if leg.kind == "goto" else MAV_CMD_NAV_LAND

    def _wait(self, add: Callable, leg: Leg, t_prev: float, utc_offset_s: float) -> None:
        """The item that waits for the hour ``leg.expect_s``: a NAV_DELAY for the time of day, else for
        the seconds from the previous item's expected end (in the air, ``air_wait`` where the UAV is)."""
        rel = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        if self.wait == TIME_OF_DAY:
            tod = (leg.expect_s + utc_offset_s) % 86400.0
            p = (-1.0, tod // 3600, tod % 3600 // 60, tod % 60)
        else:
            secs = max(0.0, leg.expect_s - t_prev) if math.isfinite(t_prev) else 0.0
            if leg.air and self.air_wait != MAV_CMD_NAV_DELAY:
                add(self.air_wait, leg, leg.x, leg.y, leg.alt, (secs, 0.0, 0.0, 0.0), rel, WAIT)
                return
            p = (secs, -1.0, -1.0, -1.0)
        if self.wait_frame == rel:
            add(MAV_CMD_NAV_DELAY, leg, leg.x, leg.y, leg.alt, p, rel, WAIT)
        else:  # MAV_FRAME_MISSION: no position
            add(MAV_CMD_NAV_DELAY, leg, None, None, 0.0, p, self.wait_frame, WAIT)

    def same_item(self, sent: MissionItem, got: MissionItem) -> bool:
        """Does the read-back ``got`` mean what ``sent`` meant (frames, NaN, float32; ``current``
        reflects the vehicle's state and is ignored)?"""
        if sent.seq != got.seq or sent.command != got.command or sent.autocontinue != got.autocontinue:
            return False
        if self.readback_frames.get(sent.frame, sent.frame) != got.frame and sent.frame != got.frame:
            return False
        for k, (a, b) in enumerate(zip(sent.params(), got.params(), strict=True), start=1):
            a = self.readback_params.get((sent.command, k), a)
            if not _same_param(a, b, self.nan_reads_zero):
                return False
        return int(sent.x) == int(got.x) and int(sent.y) == int(got.y) and _f32(sent.z) == _f32(got.z)

    def first_difference(self, sent: list[MissionItem], got: list[MissionItem]) -> str | None:
        """None when the read-back means the upload, else one line naming the first difference."""
        if self.home_slot:  # seq 0 is the vehicle's home, whatever was sent
            sent, got = sent[1:], got[1:]
        for a, b in zip(sent, got, strict=False):
            if not self.same_item(a, b):
                return f"mission read back differs from the upload at item {a.seq}"
        if len(sent) != len(got):
            return f"mission read back has {len(got)} items, the upload {len(sent)}"
        return None


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", float(v)))[0]


def _same_param(a: float, b: float, nan_reads_zero: bool) -> bool:
    if math.isnan(a):
        return math.isnan(b) or (nan_reads_zero and b == 0.0)
    return _f32(a) == _f32(b)
