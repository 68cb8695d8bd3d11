"""The MAVLink 2 side of one emulated vehicle: a UDP endpoint that speaks like PX4 SITL.

One :class:`VehicleLink` per vehicle.  It owns the vehicle's socket, parses what clients send
(pymavlink, robust parsing: garbage is dropped), answers commands, the mission and parameter
protocols, and builds the telemetry streams.  It does no waiting of its own: the fleet loop
(``twin.fleet``) calls :meth:`VehicleLink.on_datagram`, :meth:`VehicleLink.emit_due`,
:meth:`VehicleLink.heartbeat` and :meth:`VehicleLink.tick_wall`.

Stream intervals are in *simulated* time (SET_MESSAGE_INTERVAL included); the heartbeat is in
wall-clock time (2 Hz) whatever the speed.
"""

from __future__ import annotations

import math
import socket
import struct
import time
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink

from uav_twin.twin import physics as ph
from uav_twin.twin.clock import SimClock
from uav_twin.twin.geo import LocalFrame
from uav_twin.twin.mavcodec import ENC, Encoder, FrameWriter, px4_custom_mode, px4_mode_name
from uav_twin.twin.netem import ImpairedLink, LinkFaults
from uav_twin.twin.signing import enable_signing
from uav_twin.twin.vehicle import (
    ACCEPTED,
    DENIED,
    DO_CHANGE_SPEED,
    FAILED,
    MS_ACTIVE,
    MS_NO_MISSION,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    SEV_WARNING,
    SUPPORTED_MISSION_COMMANDS,
    UNSUPPORTED,
    MissionItem,
    Vehicle,
)


class FleetHost(Protocol):
    """What a vehicle link needs of the fleet that runs it (:class:`twin.fleet.FleetEmulator`)."""

    clock: SimClock
    muted: bool

    def sync_vehicle(self, link: VehicleLink) -> None: ...


M = mavlink
HEARTBEAT_PERIOD_S = 0.5  # wall clock
DEFAULT_INTERVAL_S = 10.0  # simulated
VERTICAL_INTERVAL_S = 1.0  # simulated, while changing level
MIN_INTERVAL_S = 0.01  # simulated; faster requests are clamped
MAX_MISSION_ITEMS = 1000
MISSION_RETRY_S = 1.5  # wall: re-request a missing item after this long (MAVLink mission spec)
MISSION_MAX_RETRIES = 5
_POSITION_COMMANDS = {NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF}
_REL_FRAMES = {
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}
_AMSL_FRAMES = {M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT}
_INT_FRAME = {M.MAV_FRAME_GLOBAL: M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT: 6, 10: 11}
_FLOAT_FRAME = {v: k for k, v in _INT_FRAME.items()}

# Streams: message id -> builder name.  All default to 10 s simulated (1 s while changing level).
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
}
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
_CAPS = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
# MAV_CMD_INJECT_FAILURE (param1 FAILURE_UNIT, param2 FAILURE_TYPE, param3 instance, param4 here:
# the capacity left in % for a battery SLOW / INTERMITTENT / WRONG / ... fault, default 50)
_FAILURE_BATTERY = M.FAILURE_UNIT_SYSTEM_BATTERY
_FAILURE_MOTOR = M.FAILURE_UNIT_SYSTEM_MOTOR
DEFAULT_CAPACITY_LEFT = 0.5
_PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 0xFF  # v1.15.0 release
_V_EMPTY, _V_FULL = 19.8, 25.2  # 6S pack voltage, V


class _Upload:
    __slots__ = (
        "count", "expected", "int_mode", "items", "last_rx", "last_tx", "mission_type", "partner", "retries",
    )  # fmt: skip

    def __init__(self, partner: tuple[int, int], count: int, mission_type: int, now: float):
        self.partner = partner
        self.count = count
        self.mission_type = mission_type
        self.items: list[MissionItem] = []
        self.expected = 0
        self.int_mode = True
        self.last_tx = now
        self.last_rx = now  # wall time the partner last moved the upload on
        self.retries = 0


class VehicleLink:
    """MAVLink endpoint of one vehicle (sysid = vehicle.index + 1, compid 1)."""

    def __init__(
        self,
        fleet: FleetHost,
        vehicle: Vehicle,
        sock: socket.socket,
        remote: tuple[str, int],
        frame: LocalFrame,
    ):
        self.fleet = fleet
        self.clock = fleet.clock
        self.v = vehicle
        self.sock = sock
        self.remote = remote
        self.geo = frame
        self.sysid = vehicle.sysid
        self.w = FrameWriter(self.sysid, 1)
        self.parser = M.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        self.parser.robust_parsing = True
        s = vehicle.s
        self.s = s
        self.ground_amsl = s.site.origin_alt
        # streams
        self.override: dict[int, float] = {}  # msgid -> interval s (inf = off)
        self.due: dict[int, float] = dict.fromkeys(STREAMS, 0.0)
        self.next_due = 0.0
        # counters
        self.bytes_sent = 0
        self.frames_sent = 0
        self.datagrams_sent = 0
        self.rx_messages = 0
        self.rx_bad = 0  # garbage, bad CRC, truncated frames
        self.rx_wrong_target = 0  # for another system or component
        self.rx_rejected = 0  # unsigned or wrongly signed (signing on)
        self.rx_errors = 0  # a handler failed on a field value (defensive)
        self.cmd_refused = 0  # COMMAND_ACKs sent with a result other than ACCEPTED
        self.mission_refused = 0  # MISSION_ACKs sent with an error (upload refused or cancelled)
        # link faults and "unplugging" (twin.netem; wall-clock times)
        self.tx_fault: ImpairedLink | None = None
        self.rx_fault: ImpairedLink | None = None
        self.down = False  # unplugged: nothing goes out or comes in
        self.down_until = 0.0  # wall time when an unplug(..., wall_s) ends; 0 = none
        self.impaired = False  # any of the above: send/receive take the slow path
        self.tx_unplugged = 0  # datagrams not sent / not received while unplugged
        self.rx_unplugged = 0
        self.signed = False
        self.last_heartbeat_wall = 0.0
        self.hb_max_gap = 0.0
        self.upload: _Upload | None = None
        self._last_upload_done: tuple[tuple[int, int], int] | None = None
        home_lat, home_lon = frame.to_geodetic(vehicle.home[0], vehicle.home[1], 0.0)
        self.home_lat_e7 = round(home_lat * 1e7)
        self.home_lon_e7 = round(home_lon * 1e7)
        self.failure_enabled = 1  # SYS_FAILURE_EN (PX4's default is 0; the twin is for fault tests)
        self.params = self._make_params()
        self.param_names = list(self.params)
        self._pending: list[bytes] = []
        self._seg_geo: tuple | None = None

    @property
    def rx_dropped(self) -> int:
        """Everything received and not acted on (bad + wrong target + rejected + errors)."""
        return self.rx_bad + self.rx_wrong_target + self.rx_rejected + self.rx_errors

    # ------------------------------------------------------------------ link faults, signing
    def set_faults(self, faults: LinkFaults | None, seed: int = 0) -> None:
        """Impair both directions of this link (one seeded ImpairedLink each); None = clean."""
        if faults is None or not faults.active:
            self.tx_fault = self.rx_fault = None
        else:
            self.tx_fault = ImpairedLink(faults, seed=seed * 2 + 1)
            self.rx_fault = ImpairedLink(faults, seed=seed * 2 + 2)
        self._update_impaired()

    def set_down(self, down: bool, until: float = 0.0) -> None:
        """Unplug (True) or plug back (False) the link; ``until``: wall time it plugs back."""
        self.down = bool(down)
        self.down_until = until if down else 0.0
        self._update_impaired()

    def _update_impaired(self) -> None:
        self.impaired = self.down or self.tx_fault is not None

    def enable_signing(self, key: bytes, link_id: int) -> None:
        """Sign what goes out; accept only signed messages (HEARTBEAT / RADIO_STATUS excepted)."""
        self.w.enable_signing(key, link_id)
        enable_signing(self.parser, key, link_id, sign_outgoing=False)
        self.signed = True

    def next_fault_due(self) -> float | None:
        """Wall time of the next delayed datagram (either way) or the end of an unplug."""
        best = self.down_until or None
        for q in (self.tx_fault, self.rx_fault):
            if q is not None:
                t = q.next_due()
                if t is not None and (best is None or t < best):
                    best = t
        return best

    def drain_faults(self, now: float) -> None:
        """Deliver the delayed datagrams due by ``now`` (both ways); end an unplug that is over."""
        if self.down_until and now >= self.down_until:
            self.set_down(False)
        if self.tx_fault is not None:
            for data, n in self.tx_fault.due(now):
                if self.down:
                    self.tx_unplugged += 1
                elif not self.fleet.muted:
                    self._sendto(data, n)
        if self.rx_fault is not None:
            for data, addr in self.rx_fault.due(now):
                if self.down:
                    self.rx_unplugged += 1
                else:
                    self.on_datagram(data, addr)

    def receive(self, data: bytes, addr: tuple[str, int]) -> None:
        """A datagram from the socket: through the link faults, then :meth:`on_datagram`."""
        if not self.impaired:
            self.on_datagram(data, addr)
            return
        if self.down:
            self.rx_unplugged += 1
            return
        if self.rx_fault is None:
            self.on_datagram(data, addr)
            return
        for d, a in self.rx_fault.submit((data, addr), time.monotonic()):  # type: ignore[arg-type]
            self.on_datagram(d, a)

    def counters(self) -> dict[str, Any]:
        """This vehicle's counters (one entry of ``fleet.stats()["vehicles"]``)."""
        out: dict[str, Any] = {
            "sysid": self.sysid,
            "frames_sent": self.frames_sent,
            "datagrams_sent": self.datagrams_sent,
            "rx_messages": self.rx_messages,
            "rx_dropped": self.rx_dropped,
            "rx_bad": self.rx_bad,
            "rx_wrong_target": self.rx_wrong_target,
            "rx_rejected": self.rx_rejected,
            "rx_errors": self.rx_errors,
            "cmd_refused": self.cmd_refused,
            "mission_refused": self.mission_refused,
            "heartbeat_max_gap_s": self.hb_max_gap,
            "down": self.down,
            "tx_unplugged": self.tx_unplugged,
            "rx_unplugged": self.rx_unplugged,
            "signed": self.signed,
        }
        for name, q in (("tx", self.tx_fault), ("rx", self.rx_fault)):
            st = q.stats if q is not None else None
            for f in ("passed", "dropped", "duplicated", "delayed", "reordered"):
                out[f"{name}_link_{f}"] = getattr(st, f) if st is not None else 0
        if self.signed:
            sg = self.parser.signing
            out["sig_good"] = sg.goodsig_count
            out["sig_bad"] = sg.badsig_count
            out["sig_unsigned_accepted"] = sg.unsigned_count
        return out

    # ------------------------------------------------------------------ sending
    def send(self, frames: list[bytes] | bytes) -> None:
        data = frames if isinstance(frames, bytes) else b"".join(frames)
        if not data or self.fleet.muted:
            return
        n = 1 if isinstance(frames, bytes) else len(frames)
        if self.impaired:
            if self.down:
                self.tx_unplugged += 1
                return
            if self.tx_fault is not None:
                for d, k in self.tx_fault.submit((data, n), time.monotonic()):  # type: ignore[arg-type]
                    self._sendto(d, k)
                return
        self._sendto(data, n)

    def _sendto(self, data: bytes, n: int) -> None:
        try:
            self.sock.sendto(data, self.remote)
        except (BlockingIOError, InterruptedError):
            return  # socket buffer full: drop, like a saturated radio
        except OSError:
            return
        self.bytes_sent += len(data)
        self.datagrams_sent += 1
        self.frames_sent += n

    def heartbeat(self, wall_now: float) -> bytes:
        v = self.v
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if v.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if v.mode.startswith("AUTO"):
            base |= (
                M.MAV_MODE_FLAG_AUTO_ENABLED
                | M.MAV_MODE_FLAG_STABILIZE_ENABLED
                | M.MAV_MODE_FLAG_GUIDED_ENABLED
            )
        else:
            base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if v.failed:
            status = M.MAV_STATE_EMERGENCY if v.armed else M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE if v.armed else M.MAV_STATE_STANDBY
        if self.last_heartbeat_wall:
            self.hb_max_gap = max(self.hb_max_gap, wall_now - self.last_heartbeat_wall)
        self.last_heartbeat_wall = wall_now
        return self.w.frame(
            ENC["heartbeat"],
            M.MAV_TYPE_QUADROTOR,
            M.MAV_AUTOPILOT_PX4,
            base,
            px4_custom_mode(v.mode),
            status,
            3,
        )

    # ------------------------------------------------------------------ vehicle events
    def flush_events(self) -> None:
        """Turn the vehicle's outbox into frames (sent with the next datagram)."""
        v = self.v
        if not v.outbox:
            return
        out = self._pending
        for ev in v.outbox:
            kind = ev[0]
            if kind == "text":
                out.append(self._statustext(ev[1], ev[2]))
            elif kind == "current":
                out.append(self._build("mission_current"))
            elif kind == "reached":
                out.append(self.w.frame(ENC["mission_item_reached"], ev[1]))
        v.outbox.clear()

    def _statustext(self, severity: int, text: str) -> bytes:
        return self.w.frame(ENC["statustext"], severity, text.encode()[:50], 0, 0)

    def flush_pending(self) -> None:
        if self._pending:
            self.send(self._pending)
            self._pending = []

    # ------------------------------------------------------------------ streams
    def interval(self, msgid: int) -> float:
        iv = self.override.get(msgid)
        if iv is not None:
            return iv
        return VERTICAL_INTERVAL_S if self.v.vertical else DEFAULT_INTERVAL_S

    def regrid(self, t: float) -> None:
        """A vertical move started or ended at ``t``: default-rate streams sample now."""
        for msgid in self.due:
            if msgid not in self.override:
                self.due[msgid] = min(self.due[msgid], t)
        self.next_due = min(self.due.values())

    def emit_due(self, t: float) -> None:
        """Send every stream due at (or before) simulated time ``t``; state is the vehicle's now."""
        frames = self._pending
        self._pending = []
        eps = 1e-9
        for msgid, due in self.due.items():
            if due <= t + eps:
                frames.extend(self._stream(msgid))
                iv = self.interval(msgid)
                nxt = (math.floor(t / iv + 1e-9) + 1.0) * iv if math.isfinite(iv) else math.inf
                if msgid in _HOURLY:  # also exactly at every whole hour, whatever the interval
                    nxt = min(nxt, (math.floor(t / 3600.0 + 1e-9) + 1.0) * 3600.0)
                self.due[msgid] = nxt
        self.next_due = min(self.due.values())
        self.send(frames)

    def _stream(self, msgid: int) -> list[bytes]:
        name = STREAMS[msgid]
        if name == "named_values":
            return self._named_values()
        return [self._build(name)]

    def _named_values(self) -> list[bytes]:
        v = self.v
        tb = int(v.t * 1000.0) & 0xFFFFFFFF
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

    def _latlon(self) -> tuple[int, int]:
        v = self.v
        lat, lon = self.geo.to_geodetic(v.x, v.y, v.alt)
        return round(lat * 1e7), round(lon * 1e7)

    def _build(self, name: str) -> bytes:
        v = self.v
        f = self.w.frame
        tb = int(v.t * 1000.0) & 0xFFFFFFFF
        if name == "global_position_int":
            lat, lon = self._latlon()
            vx, vy, vz = v.velocity
            return f(
                ENC[name],
                tb,
                lat,
                lon,
                round((self.ground_amsl + v.alt) * 1000.0),
                round(v.alt * 1000.0),
                _i16(vy * 100.0),
                _i16(vx * 100.0),
                _i16(-vz * 100.0),
                round(math.degrees(v.heading) * 100.0) % 36000,
            )
        if name == "battery_status":
            soc = v.battery_wh / v.cap
            volt = _V_EMPTY + (_V_FULL - _V_EMPTY) * soc
            net_w = v.power_w - v.harvest_power_now() if v.alt > 1e-6 else 0.0
            cur = _i16(net_w / volt * 100.0)
            e0 = self.s.battery.initial_wh
            consumed_wh = e0 - v.battery_wh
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
            return f(
                ENC[name],
                0,
                M.MAV_BATTERY_FUNCTION_ALL,
                M.MAV_BATTERY_TYPE_LIPO,
                32767,
                [int(volt * 1000.0)] + [65535] * 9,
                cur,
                round(consumed_wh / volt * 1000.0),
                round(consumed_wh * 36.0),
                round(100.0 * soc),
                0,
                state,
                [0, 0, 0, 0],
                0,
                M.MAV_BATTERY_FAULT_DEEP_DISCHARGE if v.failed else 0,
            )
        if name == "sys_status":
            soc = v.battery_wh / v.cap
            volt = _V_EMPTY + (_V_FULL - _V_EMPTY) * soc
            net_w = v.power_w - v.harvest_power_now() if v.alt > 1e-6 else 0.0
            bad = M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK
            health = _SENSORS & ~bad if v.failed else _SENSORS  # empty: not armable
            return f(
                ENC[name],
                _SENSORS,
                _SENSORS,
                health,
                100,
                int(volt * 1000.0),
                _i16(net_w / volt * 100.0),
                round(100.0 * soc),
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            )
        if name == "system_time":
            return f(ENC[name], int((self.clock.epoch_unix + v.t) * 1e6), tb)
        if name == "attitude":
            yaw = v.heading if v.heading <= math.pi else v.heading - 2.0 * math.pi
            return f(ENC[name], tb, 0.0, 0.0, yaw, 0.0, 0.0, 0.0)
        if name == "extended_sys_state":
            return f(ENC[name], M.MAV_VTOL_STATE_UNDEFINED, v.landed_state)
        if name == "home_position":
            hx, hy = v.home
            return f(
                ENC[name],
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
                int((self.clock.epoch_unix + v.t) * 1e6),
            )
        if name == "mission_current":
            n = len(v.mission)
            seq = min(v.current, max(0, n - 1)) if n else 0
            return f(
                ENC[name],
                seq,
                n if v.mission_state != MS_NO_MISSION else 65535,
                v.mission_state,
                1 if v.mode == "AUTO.MISSION" else 0,
            )
        if name == "autopilot_version":
            return f(
                ENC[name],
                _CAPS,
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
        raise KeyError(name)  # pragma: no cover

    # ------------------------------------------------------------------ receiving
    def on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        # One datagram holds whole frames: parse it on its own, so a garbled or truncated
        # frame can never swallow the start of the next datagram.
        p = self.parser
        p.buf = bytearray(data)
        p.buf_index = 0
        p.expected_length = 8
        p.have_prefix_error = False
        msgs = []
        for _ in range(1000):
            try:
                m = p.parse_char(b"")
            except Exception:  # garbled input must never take the vehicle down
                self.rx_bad += 1
                break
            if m is None:
                if len(p.buf) - p.buf_index > 0:
                    self.rx_bad += 1  # a truncated frame at the end of the datagram
                break
            msgs.append(m)
        p.buf = bytearray()
        p.buf_index = 0
        if not msgs:
            return
        for msg in msgs:
            try:
                self._on_message(msg, addr)
            except Exception:  # pragma: no cover - defensive: a bad field value
                self.rx_errors += 1
        self.flush_events()
        self.flush_pending()

    def _on_message(self, msg: Any, addr: tuple[str, int]) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA" or msg.get_msgId() < 0:
            if getattr(msg, "reason", "") == "Invalid signature":
                self.rx_rejected += 1
            else:
                self.rx_bad += 1
            return
        tsys = getattr(msg, "target_system", 0)
        if tsys not in (0, self.sysid):
            self.rx_wrong_target += 1
            return
        tcomp = getattr(msg, "target_component", 0)
        if tcomp not in (0, 1):
            self.rx_wrong_target += 1
            return
        self.rx_messages += 1
        self.remote = addr  # answer whoever last wrote to us
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        handler = _HANDLERS.get(mtype)
        if handler is not None:
            # everything is computed at the vehicle's current simulated time
            self.fleet.sync_vehicle(self)
            handler(self, msg, partner)

    # ------------------------------------------------------------------ commands
    def _ack(self, command: int, result: int, partner: tuple[int, int]) -> None:
        if result != ACCEPTED:
            self.cmd_refused += 1
        self._pending.append(self.w.frame(ENC["command_ack"], command, result, 0, 0, partner[0], partner[1]))

    def _h_command_long(self, msg: Any, partner: tuple[int, int]) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg.command, p, partner)

    def _h_command_int(self, msg: Any, partner: tuple[int, int]) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(msg.command, p, partner, frame=msg.frame)

    def _command(
        self, cmd: int, p: tuple[float, ...], partner: tuple[int, int], frame: int | None = None
    ) -> None:
        try:
            res, after = self._do_command(cmd, p, frame)
        except (ValueError, OverflowError):  # NaN / inf where an integer parameter is needed
            res, after = M.MAV_RESULT_DENIED, []
        self._ack(cmd, res, partner)
        self._pending.extend(after)
        self.flush_events()

    def _do_command(self, cmd: int, p: tuple[float, ...], frame: int | None) -> tuple[int, list[bytes]]:
        v = self.v
        after: list[bytes] = []
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            res = v.arm(p[0] > 0.5, force=abs(p[1] - 21196.0) < 0.5)
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            alt = p[6]
            if math.isfinite(alt):
                alt = alt if frame in _REL_FRAMES else alt - self.ground_amsl
            res = v.takeoff(alt if math.isfinite(alt) else None)
        elif cmd == M.MAV_CMD_NAV_LAND:
            res = v.land()
        elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            res = v.return_to_launch()
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            name = (
                px4_mode_name(int(p[1]), int(p[2]))
                if int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                else None
            )
            res = v.set_mode(name) if name else UNSUPPORTED
            if name == "AUTO.MISSION" and res == ACCEPTED:
                self.clock.resume()
        elif cmd == M.MAV_CMD_MISSION_START:
            first = int(p[0]) if math.isfinite(p[0]) and p[0] > 0 else 0
            res = v.start_mission(first)
            if res == ACCEPTED:
                self.clock.resume()
        elif cmd == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            res = v.set_current(int(p[0])) if math.isfinite(p[0]) else DENIED
        elif cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            res = v.change_speed(int(p[0]), p[1])
        elif cmd == M.MAV_CMD_INJECT_FAILURE:
            res = self._inject_failure(p)
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            res, after = self._request_message(int(p[0]) if math.isfinite(p[0]) else -1)
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            res, after = ACCEPTED, [self._build("autopilot_version")]
        elif cmd == M.MAV_CMD_GET_HOME_POSITION:
            res, after = ACCEPTED, [self._build("home_position")]
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            res = self._set_interval(int(p[0]), p[1])
        elif cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msgid = int(p[0])
            iv = self.interval(msgid) if msgid in STREAMS else -1
            res = ACCEPTED if msgid in STREAMS else UNSUPPORTED
            if res == ACCEPTED:
                us = -1 if not math.isfinite(iv) else int(iv * 1e6)
                after = [self.w.frame(ENC_MESSAGE_INTERVAL, msgid, us)]
        else:
            res = UNSUPPORTED
        return res, after

    def _inject_failure(self, p: tuple[float, ...]) -> int:
        """MAV_CMD_INJECT_FAILURE, as PX4 (needs SYS_FAILURE_EN = 1) for the units the twin models."""
        if self.failure_enabled != 1:
            self._pending.append(self._statustext(SEV_WARNING, "Failure injection disabled (SYS_FAILURE_EN)"))
            return DENIED
        unit, ftype = int(p[0]), int(p[1])
        v = self.v
        if unit == _FAILURE_BATTERY:
            if ftype == M.FAILURE_TYPE_OK:
                return ACCEPTED if not v.battery_fault else DENIED  # a battery is not repaired in flight
            if ftype == M.FAILURE_TYPE_OFF:
                return v.inject("battery_off")
            left = p[3] / 100.0 if math.isfinite(p[3]) and p[3] > 0 else DEFAULT_CAPACITY_LEFT
            return v.inject("capacity", left)
        if unit == _FAILURE_MOTOR:
            return v.inject("motor_ok" if ftype == M.FAILURE_TYPE_OK else "motor_off")
        return UNSUPPORTED

    def _request_message(self, msgid: int) -> tuple[int, list[bytes]]:
        if msgid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return ACCEPTED, [self._build("autopilot_version")]
        if msgid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return ACCEPTED, [self.heartbeat(time.monotonic())]
        if msgid in STREAMS:
            return ACCEPTED, self._stream(msgid)
        return UNSUPPORTED, []

    def _set_interval(self, msgid: int, interval_us: float) -> int:
        if msgid not in STREAMS:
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

    # ------------------------------------------------------------------ parameters
    def _make_params(self) -> dict[str, tuple[float, bool]]:
        s = self.s
        af = s.airframe
        return {
            "MIS_TAKEOFF_ALT": (self.v.takeoff_alt, True),
            "SYS_FAILURE_EN": (1.0, True),
            "TWIN_V_LV": (af.v_lv, False),
            "TWIN_V_UP": (af.v_up, False),
            "TWIN_V_DN": (af.v_dn, False),
            "TWIN_CAP_WH": (s.battery.capacity_wh, False),
            "TWIN_H_GND": (s.levels.ground, False),
            "TWIN_H_SRV": (s.levels.serve, False),
            "TWIN_H_CHG": (s.levels.charge, False),
            "TWIN_P_HOVER": (ph.hover_power(s), False),
            "TWIN_P_CLIMB": (ph.climb_power(s), False),
            "TWIN_P_DESC": (ph.descent_power(s), False),
            "TWIN_P_LEVEL": (float(ph.total_power(s, af.v_lv, 0.0)), False),
            "TWIN_WEIGHT_N": (af.weight_n, False),
            "TWIN_PANEL_M2": (s.solar.panel_area, False),
            "TWIN_ETA_C": (s.solar.eta_c, False),
            "TWIN_HOME_E": (self.v.home[0], False),
        }

    def _param_value(self, name: str) -> bytes:
        value, _rw = self.params[name]
        ptype = M.MAV_PARAM_TYPE_REAL32
        if name == "MIS_TAKEOFF_ALT":
            value = self.v.takeoff_alt
        elif name == "SYS_FAILURE_EN":  # INT32, bytes of the int in the float field (as PX4)
            ptype = M.MAV_PARAM_TYPE_INT32
            value = struct.unpack("<f", struct.pack("<i", self.failure_enabled))[0]
        idx = self.param_names.index(name)
        return self.w.frame(ENC["param_value"], name.encode(), float(value), ptype, len(self.params), idx)

    def _h_param_request_list(self, msg: Any, partner: tuple[int, int]) -> None:
        self._pending.extend(self._param_value(n) for n in self.param_names)

    def _h_param_request_read(self, msg: Any, partner: tuple[int, int]) -> None:
        name = _pname(msg.param_id)
        if msg.param_index >= 0:
            if msg.param_index < len(self.param_names):
                self._pending.append(self._param_value(self.param_names[msg.param_index]))
            return
        if name in self.params:
            self._pending.append(self._param_value(name))

    def _h_param_set(self, msg: Any, partner: tuple[int, int]) -> None:
        name = _pname(msg.param_id)
        if name not in self.params:
            self._pending.append(self._statustext(SEV_WARNING, f"Unknown parameter {name}"))
            return
        _value, rw = self.params[name]
        if rw and math.isfinite(msg.param_value):
            if name == "MIS_TAKEOFF_ALT":
                self.v.takeoff_alt = max(0.0, float(msg.param_value))
            elif name == "SYS_FAILURE_EN":
                if msg.param_type == M.MAV_PARAM_TYPE_REAL32:
                    iv = round(msg.param_value)
                else:
                    iv = struct.unpack("<i", struct.pack("<f", msg.param_value))[0]
                self.failure_enabled = 1 if iv == 1 else 0
        elif not rw:
            self._pending.append(self._statustext(SEV_WARNING, f"Parameter {name} is read-only"))
        self._pending.append(self._param_value(name))

    # ------------------------------------------------------------------ mission protocol
    def _mission_ack(self, partner: tuple[int, int], result: int, mission_type: int = 0) -> None:
        if result != M.MAV_MISSION_ACCEPTED:
            self.mission_refused += 1
        self._pending.append(self.w.frame(ENC["mission_ack"], partner[0], partner[1], result, mission_type))

    def _request_item(self, up: _Upload) -> None:
        name = "mission_request_int" if up.int_mode else "mission_request"
        self._pending.append(
            self.w.frame(ENC[name], up.partner[0], up.partner[1], up.expected, up.mission_type)
        )
        up.last_tx = time.monotonic()

    def _h_mission_count(self, msg: Any, partner: tuple[int, int]) -> None:
        mt = getattr(msg, "mission_type", 0)
        if mt != M.MAV_MISSION_TYPE_MISSION:
            self._mission_ack(partner, M.MAV_MISSION_UNSUPPORTED, mt)
            return
        up = self.upload
        if up is not None and up.partner != partner:
            if time.monotonic() - up.last_rx < MISSION_RETRY_S:
                self._mission_ack(partner, M.MAV_MISSION_DENIED, mt)
                return
            # an upload its partner abandoned does not lock the vehicle: cancel it, take the new one
            self._mission_ack(up.partner, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            self.upload = None
        if msg.count > MAX_MISSION_ITEMS:
            self.upload = None
            self._mission_ack(partner, M.MAV_MISSION_NO_SPACE, mt)
            return
        if msg.count == 0:
            self.upload = None
            self.v.clear_mission()
            self._mission_ack(partner, M.MAV_MISSION_ACCEPTED, mt)
            return
        self.upload = _Upload(partner, msg.count, mt, time.monotonic())
        self._request_item(self.upload)

    def _h_mission_item_int(self, msg: Any, partner: tuple[int, int]) -> None:
        self._mission_item(msg, partner, is_int=True)

    def _h_mission_item(self, msg: Any, partner: tuple[int, int]) -> None:
        self._mission_item(msg, partner, is_int=False)

    def _mission_item(self, msg: Any, partner: tuple[int, int], is_int: bool) -> None:
        mt = getattr(msg, "mission_type", 0)
        up = self.upload
        if up is None or up.partner != partner:
            done = self._last_upload_done
            if done is not None and done[0] == partner and msg.seq == done[1] - 1:
                self._mission_ack(partner, M.MAV_MISSION_ACCEPTED, mt)  # our ACK was lost
            else:
                self._mission_ack(partner, M.MAV_MISSION_ERROR, mt)
            return
        if mt != up.mission_type:
            self.upload = None
            self._mission_ack(partner, M.MAV_MISSION_ERROR, mt)
            return
        if not is_int:
            up.int_mode = False
        if msg.seq != up.expected:
            self._request_item(up)  # out of order: ask again for the one we need
            return
        try:
            item, err = self._convert_item(msg, is_int)
        except (ValueError, OverflowError):  # a non-finite value where a number is needed
            item, err = None, M.MAV_MISSION_INVALID
        if err != M.MAV_MISSION_ACCEPTED:
            self.upload = None
            self._mission_ack(partner, err, mt)
            return
        up.items.append(item)  # type: ignore[arg-type]
        up.expected += 1
        up.retries = 0
        up.last_rx = time.monotonic()
        if up.expected < up.count:
            self._request_item(up)
            return
        self.upload = None
        self._last_upload_done = (partner, up.count)
        self.v.set_mission(up.items)
        self._mission_ack(partner, M.MAV_MISSION_ACCEPTED, mt)

    def _convert_item(self, msg: Any, is_int: bool) -> tuple[MissionItem | None, int]:
        cmd = msg.command
        if cmd not in SUPPORTED_MISSION_COMMANDS:
            return None, M.MAV_MISSION_UNSUPPORTED
        frame = msg.frame
        if is_int:
            xi, yi = int(msg.x), int(msg.y)
        else:
            if not (math.isfinite(msg.x) and math.isfinite(msg.y)):
                return None, M.MAV_MISSION_INVALID_PARAM5_X
            xi, yi = round(msg.x * 1e7), round(msg.y * 1e7)
            frame = _INT_FRAME.get(frame, frame)
        z = float(msg.z)
        rel = 0.0
        local = None
        if cmd in _POSITION_COMMANDS:
            if frame in _REL_FRAMES:
                rel = z
            elif frame in _AMSL_FRAMES:
                rel = z - self.ground_amsl
            else:
                return None, M.MAV_MISSION_UNSUPPORTED_FRAME
            if not math.isfinite(z) or (rel < 0.0 and cmd != NAV_LAND):
                return None, M.MAV_MISSION_INVALID_PARAM7
            if abs(xi) > 900_000_000:
                return None, M.MAV_MISSION_INVALID_PARAM5_X
            if abs(yi) > 1_800_000_000:
                return None, M.MAV_MISSION_INVALID_PARAM6_Y
            if xi != 0 or yi != 0:
                local = self.geo.to_local(xi / 1e7, yi / 1e7, max(rel, 0.0))
        elif cmd == NAV_DELAY:
            if not math.isfinite(msg.param1):
                return None, M.MAV_MISSION_INVALID_PARAM1
            if msg.param1 < 0:
                if not (0 <= msg.param2 < 24):
                    return None, M.MAV_MISSION_INVALID_PARAM2
                if not (0 <= msg.param3 < 60):
                    return None, M.MAV_MISSION_INVALID_PARAM3
                if not (0 <= msg.param4 < 60):
                    return None, M.MAV_MISSION_INVALID_PARAM4
        elif cmd == DO_CHANGE_SPEED:
            if msg.param1 not in (0.0, 1.0, 2.0, 3.0):
                return None, M.MAV_MISSION_INVALID_PARAM1
            if not math.isfinite(msg.param2):
                return None, M.MAV_MISSION_INVALID_PARAM2
        elif cmd == NAV_RETURN_TO_LAUNCH:
            pass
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

    def _h_mission_request_list(self, msg: Any, partner: tuple[int, int]) -> None:
        mt = getattr(msg, "mission_type", 0)
        n = len(self.v.mission) if mt == M.MAV_MISSION_TYPE_MISSION else 0
        self._pending.append(self.w.frame(ENC["mission_count"], partner[0], partner[1], n, mt))

    def _h_mission_request_int(self, msg: Any, partner: tuple[int, int]) -> None:
        self._send_item(msg, partner, True)

    def _h_mission_request(self, msg: Any, partner: tuple[int, int]) -> None:
        self._send_item(msg, partner, False)

    def _send_item(self, msg: Any, partner: tuple[int, int], as_int: bool) -> None:
        mt = getattr(msg, "mission_type", 0)
        items = self.v.mission if mt == M.MAV_MISSION_TYPE_MISSION else []
        if not 0 <= msg.seq < len(items):
            self._mission_ack(partner, M.MAV_MISSION_INVALID_SEQUENCE, mt)
            return
        it = items[msg.seq]
        cur = 1 if it.seq == self.v.current else 0
        if as_int:
            frame = self.w.frame(
                ENC["mission_item_int"],
                partner[0], partner[1], it.seq, it.frame, it.command, cur, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mt,
            )  # fmt: skip
        else:
            frame = self.w.frame(
                ENC["mission_item"],
                partner[0], partner[1], it.seq, _FLOAT_FRAME.get(it.frame, it.frame), it.command, cur,
                it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x / 1e7, it.y / 1e7, it.z, mt,
            )  # fmt: skip
        self._pending.append(frame)

    def _h_mission_ack(self, msg: Any, partner: tuple[int, int]) -> None:
        # the end of a download (nothing to keep), or the partner cancelling its upload
        if self.upload is not None and self.upload.partner == partner:
            self.upload = None

    def _h_mission_clear_all(self, msg: Any, partner: tuple[int, int]) -> None:
        mt = getattr(msg, "mission_type", 0)
        if mt in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_ALL):
            self.upload = None
            self.v.clear_mission()
        self._mission_ack(partner, M.MAV_MISSION_ACCEPTED, mt)

    def _h_mission_set_current(self, msg: Any, partner: tuple[int, int]) -> None:
        if self.v.set_current(msg.seq) != ACCEPTED:
            self._pending.append(self._statustext(SEV_WARNING, f"Mission item {msg.seq} does not exist"))
        self.flush_events()
        self._pending.append(self._build("mission_current"))

    def _h_timesync(self, msg: Any, partner: tuple[int, int]) -> None:
        if msg.tc1 == 0:
            self._pending.append(self.w.frame(ENC["timesync"], int(self.v.t * 1e9), msg.ts1))

    def _h_heartbeat(self, msg: Any, partner: tuple[int, int]) -> None:
        pass

    def _h_set_mode(self, msg: Any, partner: tuple[int, int]) -> None:
        """Legacy SET_MODE (MAVProxy, pymavlink set_mode): PX4 custom mode, no ACK defined."""
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return
        name = px4_mode_name((msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF)
        if name and self.v.set_mode(name) == ACCEPTED and name == "AUTO.MISSION":
            self.clock.resume()
        self.flush_events()

    def tick_wall(self, wall_now: float) -> None:
        """Mission-upload retries and timeouts (wall clock)."""
        up = self.upload
        if up is None or wall_now - up.last_tx < MISSION_RETRY_S:
            return
        if up.retries >= MISSION_MAX_RETRIES:
            self.upload = None
            self._mission_ack(up.partner, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
        else:
            up.retries += 1
            self._request_item(up)
        self.flush_pending()

    @property
    def mission_active(self) -> bool:
        return self.v.mission_state == MS_ACTIVE


def _i16(x: float) -> int:
    return max(-32768, min(32767, round(x)))


def _pname(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


ENC_MESSAGE_INTERVAL = Encoder(M.MAVLink_message_interval_message)

_HANDLERS = {
    "COMMAND_LONG": VehicleLink._h_command_long,
    "COMMAND_INT": VehicleLink._h_command_int,
    "PARAM_REQUEST_LIST": VehicleLink._h_param_request_list,
    "PARAM_REQUEST_READ": VehicleLink._h_param_request_read,
    "PARAM_SET": VehicleLink._h_param_set,
    "MISSION_COUNT": VehicleLink._h_mission_count,
    "MISSION_ITEM_INT": VehicleLink._h_mission_item_int,
    "MISSION_ITEM": VehicleLink._h_mission_item,
    "MISSION_REQUEST_LIST": VehicleLink._h_mission_request_list,
    "MISSION_REQUEST_INT": VehicleLink._h_mission_request_int,
    "MISSION_REQUEST": VehicleLink._h_mission_request,
    "MISSION_ACK": VehicleLink._h_mission_ack,
    "MISSION_CLEAR_ALL": VehicleLink._h_mission_clear_all,
    "MISSION_SET_CURRENT": VehicleLink._h_mission_set_current,
    "TIMESYNC": VehicleLink._h_timesync,
    "HEARTBEAT": VehicleLink._h_heartbeat,
    "SET_MODE": VehicleLink._h_set_mode,
}

__all__ = ["FAILED", "STREAMS", "VehicleLink"]
