"""The messages one vehicle sends about itself, built from its state as it is now, in three groups:

* :class:`SystemMessages`: HEARTBEAT (identity, mode, system state), STATUSTEXT, SYSTEM_TIME (the
  vehicle's UTC), MISSION_CURRENT, AUTOPILOT_VERSION, ArduPilot's EKF_STATUS_REPORT;
* :class:`PositionMessages`: GLOBAL_POSITION_INT, GPS_RAW_INT, ATTITUDE, EXTENDED_SYS_STATE,
  HOME_POSITION;
* :class:`PowerMessages`: BATTERY_STATUS, SYS_STATUS and the NAMED_VALUE_FLOATs of the energy model
  (IRRAD, P_HARV, BATT_WH, E_HARV, E_USED, BATT_CAP).

:data:`STREAMS` names the streamed ones.  What they say follows the vehicle's personality
(:mod:`twin.emulator.personality`): identity and modes, system state, GPS fix, the UTC clock.  Every
frame comes from the link's one :class:`~twin.emulator.mavcodec.FrameWriter`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from uav_twin.twin.emulator.clock import SimClock
from uav_twin.twin.emulator.mavcodec import ENC, FrameWriter
from uav_twin.twin.emulator.vehicle import Vehicle
from uav_twin.twin.model import physics as ph
from uav_twin.twin.model.geo import LocalFrame

M = mavlink
# Streams: message id -> builder name.  All default to 10 s simulated (1 s while changing level, 60 s
# on the ground; every whole hour too: :mod:`twin.emulator.link.streams`).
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
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
_PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 0xFF  # v1.15.0 release
_V_EMPTY, _V_FULL = 19.8, 25.2  # 6S pack voltage, V


def _time_boot_ms(v: Vehicle) -> int:
    return int(v.t * 1000.0) & 0xFFFFFFFF  # simulated ms since 00:00, wrapped to 32 bits


def _i16(x: float) -> int:
    """``x`` rounded and clamped to int16."""
    return max(-32768, min(32767, round(x)))


class SystemMessages:
    """Identity, mode and state, the clock, texts, the mission's progress."""

    def __init__(self, vehicle: Vehicle, writer: FrameWriter, clock: SimClock):
        self.v = vehicle
        self.p = vehicle.p
        self.w = writer
        self.clock = clock
        self.sysid = vehicle.sysid
        self.heartbeats = 0  # built so far
        self.hb_key: tuple[str, bool] = (vehicle.mode, vehicle.armed)  # what the last one said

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
        self.hb_key = (v.mode, v.armed)
        return self.w.frame(
            ENC["heartbeat"], M.MAV_TYPE_QUADROTOR, p.autopilot, base, mode.custom_mode, status, 3
        )

    def utc_us(self) -> int:
        """The vehicle's UTC, µs: the host clock (PX4) or the simulated day's 00:00 + simulated time."""
        if self.p.host_utc:
            return int(time.time() * 1e6)
        return int((self.clock.epoch_unix + self.v.t) * 1e6)

    def system_time(self) -> bytes:
        """The vehicle's UTC (µs, :meth:`utc_us`) and time since boot (simulated ms since 00:00)."""
        return self.w.frame(ENC["system_time"], self.utc_us(), _time_boot_ms(self.v))

    def mission_current(self) -> bytes:
        """Current item, total (items after the home slot; 65535: no mission on PX4), MISSION_STATE and
        mission_mode (1 in the mission mode, else the personality's)."""
        v, p = self.v, self.p
        n = len(v.mission)
        seq = min(v.current, max(0, n - 1)) if n else 0
        if v.current_unset and p.current_before_start is not None:
            seq = p.current_before_start
        total = max(0, n - p.first_item) if n else (0 if p.home_slot else 65535)
        mode = 1 if v.mode == p.mission_mode else p.mission_mode_other
        return self.w.frame(ENC["mission_current"], seq, total, v.mission_state, mode)

    def autopilot_version(self) -> bytes:
        """Capabilities (what the twin implements: mission, fence and rally protocols, COMMAND_INT,
        MAVLink 2, and the personality's parameter encoding; no MAVLink FTP), version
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

    def ekf_status_report(self) -> bytes:
        """ArduPilot's EKF status: attitude, velocities and positions good (flags 0x33f)."""
        return self.w.frame(ENC["ekf_status_report"], _EKF_OK, 0.01, 0.01, 0.01, 0.01, 0.0, 0.0)


class PositionMessages:
    """Where the vehicle is, how it moves, where its home is."""

    def __init__(self, vehicle: Vehicle, writer: FrameWriter, frame: LocalFrame, utc_us: Callable[[], int]):
        self.v = vehicle
        self.p = vehicle.p
        self.w = writer
        self.geo = frame
        self.utc_us = utc_us  # the vehicle's UTC, µs (:meth:`SystemMessages.utc_us`)
        self.ground_amsl = vehicle.s.site.origin_alt  # m AMSL of the flat ground
        home_lat, home_lon = frame.to_geodetic(vehicle.home[0], vehicle.home[1], 0.0)
        self.home_lat_e7 = round(home_lat * 1e7)  # degE7
        self.home_lon_e7 = round(home_lon * 1e7)

    def global_position_int(self) -> bytes:
        """Position (degE7, mm AMSL and above ground), velocity (cm/s NED), heading (cdeg)."""
        v = self.v
        lat, lon = self.geo.to_geodetic(v.x, v.y, v.alt)
        vx, vy, vz = v.velocity
        return self.w.frame(
            ENC["global_position_int"],
            _time_boot_ms(self.v),
            round(lat * 1e7),
            round(lon * 1e7),
            round((self.ground_amsl + v.alt) * 1000.0),
            round(v.alt * 1000.0),
            _i16(vy * 100.0),
            _i16(vx * 100.0),
            _i16(-vz * 100.0),
            round(math.degrees(v.heading) * 100.0) % 36000,
        )

    def gps_raw_int(self) -> bytes:
        """A GPS fix (the personality's fix type, 10 satellites) at the vehicle's position."""
        v = self.v
        lat, lon = self.geo.to_geodetic(v.x, v.y, v.alt)
        alt_mm = round((self.ground_amsl + v.alt) * 1000.0)
        vx, vy, _vz = v.velocity
        return self.w.frame(
            ENC["gps_raw_int"],
            _time_boot_ms(self.v) * 1000,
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

    def attitude(self) -> bytes:
        """Level attitude; yaw (rad, -pi..pi) is the direction of the last level flight."""
        h = self.v.heading
        yaw = h if h <= math.pi else h - 2.0 * math.pi
        return self.w.frame(ENC["attitude"], _time_boot_ms(self.v), 0.0, 0.0, yaw, 0.0, 0.0, 0.0)

    def extended_sys_state(self) -> bytes:
        """Landed state: on the ground, in the air, taking off or landing."""
        return self.w.frame(ENC["extended_sys_state"], M.MAV_VTOL_STATE_UNDEFINED, self.v.landed_state)

    def home_position(self) -> bytes:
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


class PowerMessages:
    """The battery and the energy model's figures."""

    def __init__(self, vehicle: Vehicle, writer: FrameWriter):
        self.v = vehicle
        self.s = vehicle.s
        self.w = writer

    def battery_capacity(self) -> bytes:
        """BATT_CAP: what the battery holds at most now, Wh (sent when asked and when it changes)."""
        return self.w.frame(ENC["named_value_float"], _time_boot_ms(self.v), b"BATT_CAP", self.v.cap)

    def named_values(self) -> list[bytes]:
        """IRRAD (W/m² above the clouds), P_HARV (W), BATT_WH, E_HARV, E_USED (Wh)."""
        v = self.v
        tb = _time_boot_ms(self.v)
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

    def pack(self) -> tuple[float, float, float]:
        """(state of charge 0..1, 6S pack voltage V, net power W drawn: negative while charging)."""
        v = self.v
        soc = v.battery_wh / v.cap
        volt = _V_EMPTY + (_V_FULL - _V_EMPTY) * soc
        net_w = v.power_w - v.harvest_power_now() if v.alt > 1e-6 else 0.0
        return soc, volt, net_w

    def battery_status(self) -> bytes:
        """Voltage (mV), current (cA = net W / V), consumed (mAh, hJ), remaining (%), state."""
        v = self.v
        soc, volt, net_w = self.pack()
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

    def sys_status(self) -> bytes:
        """Sensors (battery and pre-arm unhealthy once failed), voltage (mV), current (cA), %."""
        soc, volt, net_w = self.pack()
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
