"""A scripted pymavlink ground station that talks to a twin vehicle or a SITL vehicle alike.

:class:`Station` listens on one UDP port (where the vehicle sends), writes to whoever it last heard
(or first to a given address: PX4 SITL answers whoever wrote to it first), sends a GCS HEARTBEAT
every wall second, and records what a ground station observes: the simulated time (newest
``time_boot_ms``), HEARTBEAT mode / armed / system state and their transitions, MISSION_CURRENT,
MISSION_ITEM_REACHED, STATUSTEXT, position, landed state, GPS fix, EKF flags, home and UTC.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

M = mavlink
NAN = float("nan")
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


@dataclass
class Item:
    """One MISSION_ITEM_INT to upload (x, y degE7; z per frame)."""

    command: int
    frame: int = REL
    p1: float = 0.0
    p2: float = 0.0
    p3: float = 0.0
    p4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0


@dataclass
class Observed:
    """What the ground station saw, in simulated seconds (the vehicle's ``time_boot_ms``)."""

    reached: list[tuple[int, float]] = field(default_factory=list)  # (seq, first sim s)
    texts: list[tuple[float, int, str]] = field(default_factory=list)
    modes: list[tuple[float, int, bool]] = field(default_factory=list)  # (sim s, custom_mode, armed)
    currents: list[tuple[float, int, int]] = field(default_factory=list)  # (sim s, seq, mission_state)
    alts: list[tuple[float, float]] = field(default_factory=list)  # (its time_boot_ms s, relative alt m)
    landed: list[tuple[float, int]] = field(default_factory=list)  # (sim s, MAV_LANDED_STATE) changes


class Station:
    """One ground station (sysid 255, compid 190) for one vehicle on ``port``."""

    def __init__(self, port: int, remote: tuple[str, int] | None = None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 23)
        self.sock.settimeout(0.02)
        self.mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.addr = remote
        self.target: int | None = None
        self.last_hb_tx = 0.0
        self.sim = 0.0  # newest time_boot_ms, s
        self.hb: Any = None
        self.state: dict[str, Any] = {"fix": 0, "ekf": 0, "relalt": 0.0, "landed": None, "home": None}
        self.cur: tuple[int, int, int, int] | None = None  # seq, total, mission_state, mission_mode
        self.obs = Observed()
        self.inbox: list[Any] = []

    def close(self) -> None:
        self.sock.close()

    # ------------------------------------------------------------------ receiving
    def pump(self, wall_s: float = 0.05) -> None:
        """Read for ``wall_s`` wall seconds (and send the GCS heartbeat when due)."""
        end = time.monotonic() + wall_s
        while True:
            now = time.monotonic()
            if self.addr is not None and now - self.last_hb_tx > 1.0:
                self.last_hb_tx = now
                self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                data = b""
            if data:
                self.addr = addr
                for m in self.mav.parse_buffer(data) or []:
                    self._handle(m)
            if time.monotonic() >= end:
                return

    def _handle(self, m: Any) -> None:
        t = m.get_type()
        if t == "BAD_DATA" or m.get_srcComponent() != 1:
            return
        tb = getattr(m, "time_boot_ms", None)
        if tb:
            self.sim = max(self.sim, tb / 1000.0)
        handler = getattr(self, "_on_" + t.lower(), None)
        if handler is not None:
            handler(m)
        self.inbox.append(m)
        if len(self.inbox) > 4000:
            del self.inbox[:2000]

    def _on_heartbeat(self, m: Any) -> None:
        if m.type == M.MAV_TYPE_GCS:
            return
        self.target = m.get_srcSystem()
        armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        if self.hb is None or (self.hb.custom_mode, self.armed) != (m.custom_mode, armed):
            self.obs.modes.append((self.sim, m.custom_mode, armed))
        self.hb = m

    def _on_global_position_int(self, m: Any) -> None:
        self.state["relalt"] = m.relative_alt / 1000.0
        self.state["lat"], self.state["lon"] = m.lat, m.lon
        # stamped with its own time_boot_ms: PX4 sends position estimates of a few different ages
        self.obs.alts.append((m.time_boot_ms / 1000.0, m.relative_alt / 1000.0))

    def _on_mission_current(self, m: Any) -> None:
        key = (m.seq, m.total, m.mission_state, m.mission_mode)
        if key != self.cur:
            self.obs.currents.append((self.sim, m.seq, m.mission_state))
        self.cur = key

    def _on_mission_item_reached(self, m: Any) -> None:
        if not self.obs.reached or self.obs.reached[-1][0] != m.seq:
            self.obs.reached.append((m.seq, self.sim))

    def _on_statustext(self, m: Any) -> None:
        self.obs.texts.append((self.sim, m.severity, m.text))

    def _on_gps_raw_int(self, m: Any) -> None:
        self.state["fix"] = m.fix_type

    def _on_ekf_status_report(self, m: Any) -> None:
        self.state["ekf"] = m.flags

    def _on_extended_sys_state(self, m: Any) -> None:
        if m.landed_state != self.state["landed"]:
            self.obs.landed.append((self.sim, m.landed_state))
        self.state["landed"] = m.landed_state

    def _on_home_position(self, m: Any) -> None:
        self.state["home"] = m

    def _on_system_time(self, m: Any) -> None:
        self.state["utc_us"] = m.time_unix_usec
        if m.time_unix_usec:  # UTC - simulated time, s
            self.state["utc_off"] = m.time_unix_usec / 1e6 - m.time_boot_ms / 1e3

    @property
    def armed(self) -> bool:
        return bool(self.hb is not None and self.hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def until(self, pred: Callable[[], bool], wall_s: float) -> bool:
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            if pred():
                return True
            self.pump(0.05)
        return pred()

    def wait_sim(self, sim_s: float, wall_s: float) -> bool:
        """Pump until ``sim_s`` more simulated seconds have passed."""
        t = self.sim + sim_s
        return self.until(lambda: self.sim >= t, wall_s)

    def recv(self, mtype: str, wall_s: float = 2.0, pred: Callable[[Any], bool] | None = None) -> Any:
        """The first message of ``mtype`` (matching ``pred``) from now on, or None."""
        self.inbox.clear()
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            for i, m in enumerate(self.inbox):
                if m.get_type() == mtype and (pred is None or pred(m)):
                    del self.inbox[: i + 1]
                    return m
            self.inbox.clear()
            self.pump(0.02)
        return None

    # ------------------------------------------------------------------ sending
    def send(self, msg: Any) -> None:
        if self.addr is not None:
            self.sock.sendto(msg.pack(self.mav), self.addr)

    def command(
        self, cmd: int, *params: float, retries: int = 3, wall_s: float = 1.5, second_s: float = 0.0
    ) -> int | None:
        """COMMAND_LONG; the result of its COMMAND_ACK, or None.  ``second_s``: wait that long for a
        second ACK and take it (PX4 sends two for DO_SET_MODE)."""
        p = [*params, *[0.0] * (7 - len(params))]
        for k in range(retries):
            self.send(M.MAVLink_command_long_message(self.target, 1, cmd, k, *p))
            ack = self.recv("COMMAND_ACK", wall_s, lambda a: a.command == cmd)
            if ack is not None:
                again = self.recv("COMMAND_ACK", second_s, lambda a: a.command == cmd) if second_s else None
                return (again or ack).result
        return None

    def set_interval(self, msgid: int, hz: float) -> None:
        """SET_MESSAGE_INTERVAL without waiting for the ACK (hz <= 0: off)."""
        us = 1e6 / hz if hz > 0 else -1.0
        self.send(
            M.MAVLink_command_long_message(
                self.target, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msgid, us, 0, 0, 0, 0, 0
            )
        )

    def set_param(
        self, name: str, value: float, ptype: int, wall_s: float = 1.0, settle_s: float = 0.3
    ) -> list[Any]:
        """PARAM_SET; the PARAM_VALUEs of ``name`` (the echo first, within ``wall_s``; then those
        within ``settle_s`` of the last one); the STATUSTEXTs meanwhile are in ``obs.texts``."""
        self.send(M.MAVLink_param_set_message(self.target, 1, name.encode(), value, ptype))
        out = []
        wait = wall_s
        while True:
            m = self.recv("PARAM_VALUE", wait, lambda v: v.param_id == name)
            if m is None:
                return out
            out.append(m)
            wait = settle_s

    def get_param(self, name: str, tries: int = 2) -> Any:
        for _ in range(tries):
            self.send(M.MAVLink_param_request_read_message(self.target, 1, name.encode(), -1))
            m = self.recv("PARAM_VALUE", 1.0, lambda v: v.param_id == name)
            if m is not None:
                return m
        return None

    def upload(self, items: Sequence[Item], wall_s: float = 5.0) -> tuple[int | None, list[str]]:
        """MISSION_COUNT, the items as asked for: (MISSION_ACK type or None, the request types)."""
        self.inbox.clear()
        self.send(M.MAVLink_mission_count_message(self.target, 1, len(items), 0))
        asked: list[str] = []
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            m = self._next_of(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), end)
            if m is None:
                break
            if m.get_type() == "MISSION_ACK":
                if m.type == M.MAV_MISSION_INVALID_SEQUENCE:
                    continue  # an item answered twice (the vehicle asked again meanwhile): ignored
                return m.type, asked
            asked.append(m.get_type())
            it = items[m.seq]
            self.send(
                M.MAVLink_mission_item_int_message(
                    self.target,
                    1,
                    m.seq,
                    it.frame,
                    it.command,
                    0,
                    1,
                    it.p1,
                    it.p2,
                    it.p3,
                    it.p4,
                    it.x,
                    it.y,
                    it.z,
                    0,
                )
            )
        return None, asked

    def _next_of(self, types: tuple[str, ...], end: float) -> Any:
        """The next message of ``types`` in the inbox (what came after it stays there), or None."""
        while time.monotonic() < end:
            for i, m in enumerate(self.inbox):
                if m.get_type() in types:
                    del self.inbox[: i + 1]
                    return m
            self.inbox.clear()
            self.pump(0.02)
        return None

    def readback(self) -> list[Any] | None:
        """The stored mission, item by item (MISSION_REQUEST_LIST, MISSION_REQUEST_INT)."""
        c = None
        for _ in range(3):
            self.send(M.MAVLink_mission_request_list_message(self.target, 1, 0))
            c = self.recv("MISSION_COUNT", 1.0)
            if c is not None:
                break
        if c is None:
            return None
        out = []
        for seq in range(c.count):
            it = None
            for _ in range(3):
                self.send(M.MAVLink_mission_request_int_message(self.target, 1, seq, 0))
                it = self.recv("MISSION_ITEM_INT", 1.0, lambda m, s=seq: m.seq == s)
                if it is not None:
                    break
            out.append(it)
        self.send(M.MAVLink_mission_ack_message(self.target, 1, 0, 0))
        return out

    def texts_since(self, t: float) -> list[str]:
        return [x for s, _sev, x in self.obs.texts if s >= t - 1e-6]


def same(a: float, b: float) -> bool:
    """Equal, NaN included."""
    return (math.isnan(a) and math.isnan(b)) or a == b
