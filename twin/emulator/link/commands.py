"""MAVLink commands of one vehicle: COMMAND_LONG, COMMAND_INT and the legacy SET_MODE.

Each command is answered with COMMAND_ACK in the same loop turn; frames a command asks for
(AUTOPILOT_VERSION, HOME_POSITION, MESSAGE_INTERVAL, a requested message) follow the ACK, and the
vehicle's events (STATUSTEXT, MISSION_CURRENT) follow those.  A parameter that is NaN or infinite
where an integer is needed makes the command DENIED.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from uav_twin.twin.emulator.clock import SimClock
from uav_twin.twin.emulator.link.mission_items import REL_FRAMES
from uav_twin.twin.emulator.link.params import ParamProtocol
from uav_twin.twin.emulator.link.streams import StreamScheduler
from uav_twin.twin.emulator.link.telemetry import Telemetry
from uav_twin.twin.emulator.mavcodec import ENC
from uav_twin.twin.emulator.vehicle import ACCEPTED, DENIED, SEV_WARNING, UNSUPPORTED, Vehicle

M = mavlink
# MAV_CMD_INJECT_FAILURE (param1 FAILURE_UNIT, param2 FAILURE_TYPE, param3 instance, param4 here:
# the capacity left in % for a battery SLOW / INTERMITTENT / WRONG / ... fault, default 50)
DEFAULT_CAPACITY_LEFT = 0.5
_DISARM_FORCE = 21196.0  # ARM_DISARM param2 that disarms in the air
Params = tuple[float, ...]  # param1..param7 (COMMAND_INT: x and y as floats)
Answer = tuple[int, Sequence[bytes]]  # (MAV_RESULT, frames that go out after the COMMAND_ACK)


class CommandProtocol:
    """COMMAND_LONG / COMMAND_INT / SET_MODE for one vehicle; answers go to the telemetry queue.

    ``heartbeat(wall_now)`` is the link's heartbeat (for MAV_CMD_REQUEST_MESSAGE of HEARTBEAT).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        telemetry: Telemetry,
        streams: StreamScheduler,
        params: ParamProtocol,
        clock: SimClock,
        heartbeat: Callable[[float], bytes],
    ):
        self.v = vehicle
        self.telemetry = telemetry
        self.streams = streams
        self.params = params
        self.clock = clock
        self.heartbeat = heartbeat
        self.ground_amsl = vehicle.s.site.origin_alt  # m AMSL of the flat ground
        self.refused = 0  # COMMAND_ACKs sent with a result other than ACCEPTED
        self._commands: dict[int, Callable[[Params, int | None], Answer]] = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            M.MAV_CMD_NAV_LAND: lambda p, frame: (self.v.land(), ()),
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda p, frame: (self.v.return_to_launch(), ()),
            M.MAV_CMD_DO_SET_MODE: self._set_mode,
            M.MAV_CMD_MISSION_START: self._mission_start,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self._set_mission_current,
            M.MAV_CMD_DO_CHANGE_SPEED: lambda p, frame: (self.v.change_speed(int(p[0]), p[1]), ()),
            M.MAV_CMD_INJECT_FAILURE: lambda p, frame: (self._inject_failure(p), ()),
            M.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda p, frame: self._send("autopilot_version"),
            M.MAV_CMD_GET_HOME_POSITION: lambda p, frame: self._send("home_position"),
            M.MAV_CMD_SET_MESSAGE_INTERVAL: lambda p, frame: (self.streams.set_interval(int(p[0]), p[1]), ()),
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
        }

    def handlers(self) -> dict[str, Callable[[Any, tuple[int, int]], None]]:
        """The messages this protocol answers: MAVLink type name -> handler(msg, partner)."""
        out = {
            "COMMAND_LONG": self.on_command_long,
            "COMMAND_INT": self.on_command_int,
            "SET_MODE": self.on_set_mode,
        }
        if self.v.p.data_streams:
            out["REQUEST_DATA_STREAM"] = self.on_request_data_stream
        return out

    def on_request_data_stream(self, msg: Any, partner: tuple[int, int]) -> None:
        """REQUEST_DATA_STREAM (MAVProxy's and Mission Planner's stream rates): no answer."""
        self.streams.request_data_stream(msg.req_stream_id, float(msg.req_message_rate), bool(msg.start_stop))

    def on_command_long(self, msg: Any, partner: tuple[int, int]) -> None:
        """COMMAND_LONG: param1..param7 as sent (a position's altitude in param7 is AMSL)."""
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg.command, p, partner)

    def on_command_int(self, msg: Any, partner: tuple[int, int]) -> None:
        """COMMAND_INT: x, y (degE7) as param5, param6; z per ``msg.frame``."""
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(msg.command, p, partner, frame=msg.frame)

    def on_set_mode(self, msg: Any, partner: tuple[int, int]) -> None:
        """Legacy SET_MODE (MAVProxy, pymavlink set_mode): the personality's custom mode, no ACK."""
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return
        name = self.v.p.mode_of(msg.custom_mode)
        if name:
            self._switch_mode(name)
        self.telemetry.flush_events()

    def _command(self, cmd: int, p: Params, partner: tuple[int, int], frame: int | None = None) -> None:
        """Run command ``cmd``; queue its COMMAND_ACK, the frames it asked for, the vehicle's events."""
        tm = self.telemetry
        run = self._commands.get(cmd)
        try:
            res, after = run(p, frame) if run is not None else (UNSUPPORTED, ())
        except (ValueError, OverflowError):  # NaN / inf where an integer parameter is needed
            res, after = M.MAV_RESULT_DENIED, ()
        if res != ACCEPTED:
            self.refused += 1
        tm.reply("command_ack", cmd, res, 0, 0, partner[0], partner[1])
        tm.queue.extend(after)
        tm.flush_events()

    def _switch_mode(self, name: str) -> int:
        """Set mode ``name``; the mission mode also starts a paused clock.  MAV_RESULT."""
        res = self.v.set_mode(name)
        if name == self.v.p.mission_mode and res == ACCEPTED:
            self.clock.resume()
        return res

    def _send(self, name: str) -> Answer:
        """ACCEPTED, followed by one frame of message ``name``."""
        return ACCEPTED, [self.telemetry.build(name)]

    # ------------------------------------------------------------------ the commands
    def _arm_disarm(self, p: Params, frame: int | None) -> Answer:
        """param1 > 0.5 arms; param2 = 21196 forces a disarm in the air."""
        return self.v.arm(p[0] > 0.5, force=abs(p[1] - _DISARM_FORCE) < 0.5), ()

    def _takeoff(self, p: Params, frame: int | None) -> Answer:
        """param7: altitude (COMMAND_INT: per its frame; COMMAND_LONG: m above home on ArduPilot, m AMSL
        on PX4); NaN = MIS_TAKEOFF_ALT."""
        if frame is None and self.v.p.far_takeoff_stays and _far(self.v.s.site, p[4], p[5]):
            return self.v.takeoff(None, climb=False), ()
        alt = p[6]
        relative = frame in REL_FRAMES or (frame is None and self.v.p.takeoff_alt_above_home)
        if math.isfinite(alt) and not relative:
            alt -= self.ground_amsl
        return self.v.takeoff(alt if math.isfinite(alt) else None), ()

    def _set_mode(self, p: Params, frame: int | None) -> Answer:
        """MAV_CMD_DO_SET_MODE: param1 base mode (custom mode flag); param2 / param3 the custom mode
        (PX4: main / sub mode, ArduPilot: the mode number in param2)."""
        if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return UNSUPPORTED, ()
        s2, s3 = self.v.p.mode_params
        custom = int(p[1]) << s2 | (int(p[2]) << s3 if s3 is not None else 0)
        name = self.v.p.mode_of(custom)
        return (self._switch_mode(name) if name else self.v.p.unknown_mode_result), ()

    def _mission_start(self, p: Params, frame: int | None) -> Answer:
        """param1 / param2: first / last item, as the personality takes them; starts a paused clock."""
        res = self.v.mission_start(p[0], p[1])
        if res == ACCEPTED:
            self.clock.resume()
        return res, ()

    def _set_mission_current(self, p: Params, frame: int | None) -> Answer:
        """MAV_CMD_DO_SET_MISSION_CURRENT param1: the item to jump to (PX4: unsupported)."""
        if not self.v.p.do_set_current:
            return UNSUPPORTED, ()
        return (self.v.set_current(int(p[0])) if math.isfinite(p[0]) else DENIED), ()

    def _inject_failure(self, p: Params) -> int:
        """MAV_CMD_INJECT_FAILURE, as PX4 (needs SYS_FAILURE_EN = 1) for the units the twin models."""
        if self.v.params.get("SYS_FAILURE_EN", 1.0) != 1:
            self.telemetry.say(SEV_WARNING, "Failure injection disabled (SYS_FAILURE_EN)")
            return DENIED
        unit, ftype = int(p[0]), int(p[1])
        v = self.v
        if unit == M.FAILURE_UNIT_SYSTEM_BATTERY:
            if ftype == M.FAILURE_TYPE_OK:
                return ACCEPTED if not v.battery_fault else DENIED  # a battery is not repaired in flight
            if ftype == M.FAILURE_TYPE_OFF:
                return v.inject("battery_off")
            left = p[3] / 100.0 if math.isfinite(p[3]) and p[3] > 0 else DEFAULT_CAPACITY_LEFT
            return v.inject("capacity", left)
        if unit == M.FAILURE_UNIT_SYSTEM_MOTOR:
            return v.inject("motor_ok" if ftype == M.FAILURE_TYPE_OK else "motor_off")
        return UNSUPPORTED

    def _request_message(self, p: Params, frame: int | None) -> Answer:
        """MAV_CMD_REQUEST_MESSAGE param1: AUTOPILOT_VERSION, HEARTBEAT or a stream's message."""
        msgid = int(p[0]) if math.isfinite(p[0]) else -1
        if msgid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._send("autopilot_version")
        if msgid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return ACCEPTED, [self.heartbeat(time.monotonic())]
        if msgid in self.telemetry.streams:
            return ACCEPTED, self.telemetry.stream(msgid, asked=True)
        return UNSUPPORTED, ()

    def _get_message_interval(self, p: Params, frame: int | None) -> Answer:
        """MAV_CMD_GET_MESSAGE_INTERVAL param1: a stream's message id; MESSAGE_INTERVAL follows."""
        msgid = int(p[0])
        if msgid not in self.telemetry.streams:
            return UNSUPPORTED, ()
        frame = self.telemetry.w.frame(ENC["message_interval"], msgid, self.streams.interval_us(msgid))
        return ACCEPTED, [frame]


#: deg of latitude or longitude from the site beyond which a take-off position is "far" (not in the area)
FAR_DEG = 1.0


def _far(site: Any, lat: float, lon: float) -> bool:
    """Is (``lat``, ``lon``) deg a position far from the site (both finite, either more than
    :data:`FAR_DEG` away)?"""
    if not (math.isfinite(lat) and math.isfinite(lon)):
        return False
    return abs(lat - site.origin_lat) > FAR_DEG or abs(lon - site.origin_lon) > FAR_DEG
