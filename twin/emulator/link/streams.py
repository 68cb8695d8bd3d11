"""Telemetry of one vehicle: the message builders and the stream scheduler.

:class:`Telemetry` builds every frame the vehicle sends about itself (the streamed messages,
HEARTBEAT, STATUSTEXT, the vehicle's mission events) with the link's one
:class:`~twin.emulator.mavcodec.FrameWriter`, and keeps the queue of frames that go out with the link's next
datagram.  :class:`StreamScheduler` says which streams are due when.

Stream intervals are in *simulated* seconds: each stream samples on a grid aligned to multiples of
its interval (10 s by default, 1 s while the vehicle changes altitude; GPS_RAW_INT and
EKF_STATUS_REPORT only when asked for), the hourly streams also at every whole simulated hour, and
SET_MESSAGE_INTERVAL overrides the default per stream.  What the messages say follows the vehicle's
personality (:mod:`twin.emulator.personality`): identity and modes, system state, GPS fix, the UTC clock.
"""

from __future__ import annotations

import math
import time
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from uav_twin.twin.emulator.clock import SimClock
from uav_twin.twin.emulator.mavcodec import ENC, FrameWriter
from uav_twin.twin.emulator.vehicle import ACCEPTED, DENIED, UNSUPPORTED, Vehicle
from uav_twin.twin.model import physics as ph
from uav_twin.twin.model.geo import LocalFrame

M = mavlink
DEFAULT_INTERVAL_S = 10.0  # simulated
VERTICAL_INTERVAL_S = 1.0  # simulated, while changing level
GROUND_INTERVAL_S = 60.0  # simulated, on the ground (the battery drains at P_static alone); not SYSTEM_TIME
MIN_INTERVAL_S = 0.01  # simulated; faster requests are clamped

# Streams: message id -> builder name.  All default to 10 s simulated (1 s while changing level, 60 s
# on the ground; every whole hour too, see _HOURLY).
STREAMS = {
    M.MAVLINK_MSG_ID_SYS_STATUS: "sys_status",
    M.MAVLINK_MSG_ID_SYSTEM_TIME: "system_time",
    M.MAVLINK_MSG_ID_ATTITUDE: "attitude",
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "global_position_int",
    M.MAVLINK_MSG_ID_MISSION_CURRENT: "mission_current",
    M.MAVLINK_MSG_ID_BATTERY_STATUS: "battery_status",
    M.MAVLINK_MSG_ID_HOME_POSITION: "home_position",
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: "extended_sys_state",
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: "named_values",
    M.MAVLINK_MSG_ID_GPS_RAW_INT: "gps_raw_int",
}
EKF_STATUS_REPORT = 193  # ardupilotmega; sent by personalities with ``ekf_status``
#: streams whose default interval is this, simulated s, whether or not the vehicle climbs
#: streams off until a ground station asks for them (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE)
_ASKED_ONLY = {M.MAVLINK_MSG_ID_GPS_RAW_INT, EKF_STATUS_REPORT}
# streams sampled at every whole simulated hour too (exact end-of-hour battery for executors)
_HOURLY = {
    M.MAVLINK_MSG_ID_SYSTEM_TIME,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    M.MAVLINK_MSG_ID_BATTERY_STATUS,
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
}
_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
)
# reported healthy though not present: no fence is configured (MAVProxy reads a fence breach otherwise)
_HEALTHY_ABSENT = M.MAV_SYS_STATUS_GEOFENCE
_EKF_OK = 0x33F  # attitude, velocities, positions (what ArduPilot reports once its EKF uses GPS)
_CAPS = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
_PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 0xFF  # v1.15.0 release
_V_EMPTY, _V_FULL = 19.8, 25.2  # 6S pack voltage, V


class Telemetry:
    """The frames one vehicle sends about itself, all from the link's :class:`FrameWriter`.

    ``queue`` holds the frames that go out with the link's next datagram (protocol answers,
    STATUSTEXTs, mission events); :meth:`take` empties it.  Every builder reads the vehicle's
    state as it is now (the fleet brings it to the clock's time first).
    """

    def __init__(self, vehicle: Vehicle, writer: FrameWriter, clock: SimClock, frame: LocalFrame):
        self.v = vehicle
        self.s = vehicle.s
        self.w = writer
        self.clock = clock
        self.geo = frame
        self.sysid = vehicle.sysid
        self.ground_amsl = vehicle.s.site.origin_alt  # m AMSL of the flat ground
        home_lat, home_lon = frame.to_geodetic(vehicle.home[0], vehicle.home[1], 0.0)
        self.home_lat_e7 = round(home_lat * 1e7)  # degE7
        self.home_lon_e7 = round(home_lon * 1e7)
        self.p = vehicle.p
        self.queue: list[bytes] = []
        self.heartbeats = 0  # built so far
        self._hb_key: tuple[str, bool] = (vehicle.mode, vehicle.armed)  # what the last one said
        self.streams = dict(STREAMS)  # msgid -> builder name of the streams this vehicle has
        if self.p.ekf_status:
            self.streams[EKF_STATUS_REPORT] = "ekf_status_report"
        self._builders = {
            "sys_status": self._sys_status,
            "system_time": self._system_time,
            "attitude": self._attitude,
            "global_position_int": self._global_position_int,
            "mission_current": self._mission_current,
            "battery_status": self._battery_status,
            "home_position": self._home_position,
            "extended_sys_state": self._extended_sys_state,
            "autopilot_version": self._autopilot_version,
            "gps_raw_int": self._gps_raw_int,
            "ekf_status_report": self._ekf_status_report,
        }

    # ------------------------------------------------------------------ the queue
    def take(self) -> list[bytes]:
        """The queued frames, in order; the queue is empty afterwards."""
        frames = self.queue
        self.queue = []
        return frames

    def reply(self, name: str, *args: Any) -> None:
        """Queue one frame of message ``name`` (a :data:`~twin.emulator.mavcodec.ENC` key) with ``args``."""
        self.queue.append(self.w.frame(ENC[name], *args))

    def say(self, severity: int, text: str) -> None:
        """Queue a :meth:`statustext`."""
        self.queue.append(self.statustext(severity, text))

    def flush_events(self) -> None:
        """Turn the vehicle's outbox (texts, current item, item reached) into queued frames, after a
        SYSTEM_TIME of their instant for the mission events; a mode or arming change also gets a
        HEARTBEAT at once (the regular ones are 2 Hz of wall time, which
        is many simulated seconds at a high speed)."""
        v = self.v
        if (v.mode, v.armed) != self._hb_key:
            self.queue.append(self.heartbeat())
        if not v.outbox:
            return
        out = self.queue
        if any(ev[0] in ("reached", "current") for ev in v.outbox):
            out.append(self._system_time())  # the instant of the events (they carry no time)
        for ev in v.outbox:
            kind = ev[0]
            if kind == "text":
                out.append(self.statustext(ev[1], ev[2]))
            elif kind == "current":
                out.append(self._mission_current())
            elif kind == "reached":
                out.append(self.w.frame(ENC["mission_item_reached"], ev[1]))
            elif kind == "battery":  # a battery fault: its capacity and state, at once
                out.append(self._battery_capacity())
                out.append(self._battery_status())
        v.outbox.clear()

    # ------------------------------------------------------------------ builders
    def build(self, name: str) -> bytes:
        """One frame of message ``name`` (a :data:`STREAMS` name but ``named_values``, or
        ``autopilot_version``)."""
        return self._builders[name]()

    def stream(self, msgid: int, asked: bool = False) -> list[bytes]:
        """The frames of one sample of stream ``msgid`` (five for the named values; ``asked``: a
        request's answer, which also holds BATT_CAP)."""
        name = self.streams[msgid]
        if name == "named_values":
            return ([self._battery_capacity()] if asked else []) + self._named_values()
        return [self._builders[name]()]

    def statustext(self, severity: int, text: str) -> bytes:
        """A STATUSTEXT frame (MAV_SEVERITY ``severity``; text cut to 50 bytes)."""
        return self.w.frame(ENC["statustext"], severity, text.encode()[:50], 0, 0)

    def heartbeat(self) -> bytes:
        """HEARTBEAT: a quadrotor of the personality's autopilot, its mode (custom_mode and base_mode
        flags), armed flag and system state."""
        v, p = self.v, self.p
        mode = p.modes[v.mode]
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mode.base_flags
        if v.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if v.failed:
            status = M.MAV_STATE_EMERGENCY if v.armed else M.MAV_STATE_CRITICAL
        elif self.heartbeats == 0 and p.boot_status is not None:
            status = p.boot_status
        elif v.armed and not (p.active_in_air_only and v.on_ground):
            status = M.MAV_STATE_ACTIVE
        else:
            status = M.MAV_STATE_STANDBY
        self.heartbeats += 1
        self._hb_key = (v.mode, v.armed)
        return self.w.frame(
            ENC["heartbeat"], M.MAV_TYPE_QUADROTOR, p.autopilot, base, mode.custom_mode, status, 3
        )

    def utc_us(self) -> int:
        """The vehicle's UTC, µs: the host clock (PX4) or the simulated day's 00:00 + simulated time."""
        if self.p.host_utc:
            return int(time.time() * 1e6)
        return int((self.clock.epoch_unix + self.v.t) * 1e6)

    def _time_boot_ms(self) -> int:
        return int(self.v.t * 1000.0) & 0xFFFFFFFF  # simulated ms since 00:00, wrapped to 32 bits

    def _battery_capacity(self) -> bytes:
        """BATT_CAP: what the battery holds at most now, Wh (sent when asked and when it changes)."""
        return self.w.frame(ENC["named_value_float"], self._time_boot_ms(), b"BATT_CAP", self.v.cap)

    def _named_values(self) -> list[bytes]:
        """IRRAD (W/m² above the clouds), P_HARV (W), BATT_WH, E_HARV, E_USED (Wh)."""
        v = self.v
        tb = self._time_boot_ms()
        enc = ENC["named_value_float"]
        irr = float(ph.irradiance(self.s, v.t / 3600.0))
        f = self.w.frame
        return [
            f(enc, tb, b"IRRAD", irr),
            f(enc, tb, b"P_HARV", v.harvest_power_now()),
            f(enc, tb, b"BATT_WH", v.battery_wh),
            f(enc, tb, b"E_HARV", v.harvested_wh),
            f(enc, tb, b"E_USED", v.used_wh),
        ]

    def _global_position_int(self) -> bytes:
        """Position (degE7, mm AMSL and above ground), velocity (cm/s NED), heading (cdeg)."""
        v = self.v
        lat, lon = self.geo.to_geodetic(v.x, v.y, v.alt)
        vx, vy, vz = v.velocity
        return self.w.frame(
            ENC["global_position_int"],
            self._time_boot_ms(),
            round(lat * 1e7),
            round(lon * 1e7),
            round((self.ground_amsl + v.alt) * 1000.0),
            round(v.alt * 1000.0),
            _i16(vy * 100.0),
            _i16(vx * 100.0),
            _i16(-vz * 100.0),
            round(math.degrees(v.heading) * 100.0) % 36000,
        )

    def _pack(self) -> tuple[float, float, float]:
        """(state of charge 0..1, 6S pack voltage V, net power W drawn: negative while charging)."""
        v = self.v
        soc = v.battery_wh / v.cap
        volt = _V_EMPTY + (_V_FULL - _V_EMPTY) * soc
        net_w = v.power_w - v.harvest_power_now() if v.alt > 1e-6 else 0.0
        return soc, volt, net_w

    def _battery_status(self) -> bytes:
        """Voltage (mV), current (cA = net W / V), consumed (mAh, hJ), remaining (%), state."""
        v = self.v
        soc, volt, net_w = self._pack()
        consumed_wh = v.initial_wh - v.battery_wh
        if v.failed:
            state = M.MAV_BATTERY_CHARGE_STATE_FAILED
        elif net_w < 0:
            state = M.MAV_BATTERY_CHARGE_STATE_CHARGING
        elif soc < 0.1:
            state = M.MAV_BATTERY_CHARGE_STATE_CRITICAL
        elif soc < 0.2:
            state = M.MAV_BATTERY_CHARGE_STATE_LOW
        else:
            state = M.MAV_BATTERY_CHARGE_STATE_OK
        return self.w.frame(
            ENC["battery_status"],
            0,
            M.MAV_BATTERY_FUNCTION_ALL,
            M.MAV_BATTERY_TYPE_LIPO,
            32767,
            [int(volt * 1000.0)] + [65535] * 9,
            _i16(net_w / volt * 100.0),
            round(consumed_wh / volt * 1000.0),
            round(consumed_wh * 36.0),
            round(100.0 * soc),
            0,
            state,
            [0, 0, 0, 0],
            0,
            M.MAV_BATTERY_FAULT_DEEP_DISCHARGE if v.failed else 0,
        )

    def _sys_status(self) -> bytes:
        """Sensors (battery and pre-arm unhealthy once failed), voltage (mV), current (cA), %."""
        soc, volt, net_w = self._pack()
        bad = M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK
        health = (_SENSORS | _HEALTHY_ABSENT) & ~(bad if self.v.failed else 0)  # empty: not armable
        return self.w.frame(
            ENC["sys_status"],
            _SENSORS,
            _SENSORS,
            health,
            100,
            int(volt * 1000.0),
            _i16(net_w / volt * 100.0),
            round(100.0 * soc),
            *(0,) * 9,
        )

    def _system_time(self) -> bytes:
        """The vehicle's UTC (µs, :meth:`utc_us`) and time since boot (simulated ms since 00:00)."""
        return self.w.frame(ENC["system_time"], self.utc_us(), self._time_boot_ms())

    def _gps_raw_int(self) -> bytes:
        """A GPS fix (the personality's fix type, 10 satellites) at the vehicle's position."""
        v = self.v
        lat, lon = self.geo.to_geodetic(v.x, v.y, v.alt)
        alt_mm = round((self.ground_amsl + v.alt) * 1000.0)
        vx, vy, _vz = v.velocity
        return self.w.frame(
            ENC["gps_raw_int"],
            self._time_boot_ms() * 1000,
            self.p.gps_fix,
            round(lat * 1e7),
            round(lon * 1e7),
            alt_mm,
            70,
            100,
            round(math.hypot(vx, vy) * 100.0),
            round(math.degrees(v.heading) * 100.0) % 36000,
            10,
            alt_mm,
            300,
            500,
            100,
            0,
            0,
        )

    def _ekf_status_report(self) -> bytes:
        """ArduPilot's EKF status: attitude, velocities and positions good (flags 0x33f)."""
        return self.w.frame(ENC["ekf_status_report"], _EKF_OK, 0.01, 0.01, 0.01, 0.01, 0.0, 0.0)

    def _attitude(self) -> bytes:
        """Level attitude; yaw (rad, -pi..pi) is the direction of the last level flight."""
        h = self.v.heading
        yaw = h if h <= math.pi else h - 2.0 * math.pi
        return self.w.frame(ENC["attitude"], self._time_boot_ms(), 0.0, 0.0, yaw, 0.0, 0.0, 0.0)

    def _extended_sys_state(self) -> bytes:
        """Landed state: on the ground, in the air, taking off or landing."""
        return self.w.frame(ENC["extended_sys_state"], M.MAV_VTOL_STATE_UNDEFINED, self.v.landed_state)

    def _home_position(self) -> bytes:
        """Home (degE7, mm AMSL; local x, y in m NED) and the simulated unix time (µs)."""
        v = self.v
        hx, hy = v.home
        return self.w.frame(
            ENC["home_position"],
            self.home_lat_e7,
            self.home_lon_e7,
            round(self.ground_amsl * 1000.0),
            hy,
            hx,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            self.utc_us(),
        )

    def _mission_current(self) -> bytes:
        """Current item, total (items after the home slot; 65535: no mission on PX4), MISSION_STATE and
        mission_mode (1 in the mission mode, else the personality's)."""
        v, p = self.v, self.p
        n = len(v.mission)
        seq = min(v.current, max(0, n - 1)) if n else 0
        total = max(0, n - p.first_item) if n else (0 if p.home_slot else 65535)
        mode = 1 if v.mode == p.mission_mode else p.mission_mode_other
        return self.w.frame(ENC["mission_current"], seq, total, v.mission_state, mode)

    def _autopilot_version(self) -> bytes:
        """Capabilities (the twin's, no MAVLink FTP, and the personality's parameter encoding), version
        of a v1.15.0 release; uid = sysid."""
        return self.w.frame(
            ENC["autopilot_version"],
            _CAPS | self.p.capabilities,
            _PX4_VERSION,
            0,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0x26AC,
            0x11,
            self.sysid,
            [self.sysid] + [0] * 17,
        )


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

    def interval_us(self, msgid: int) -> int:
        """MESSAGE_INTERVAL's value for stream ``msgid``: simulated µs, -1 = off."""
        iv = self.interval(msgid)
        return -1 if not math.isfinite(iv) else int(iv * 1e6)


def _i16(x: float) -> int:
    """``x`` rounded and clamped to int16."""
    return max(-32768, min(32767, round(x)))
