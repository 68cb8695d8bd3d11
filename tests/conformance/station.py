"""A scripted pymavlink ground station that talks to a twin vehicle or a SITL vehicle alike.

:class:`Station` listens on one UDP port (where the vehicle sends), writes to whoever it last heard
(or first to a given address: PX4 SITL answers whoever wrote to it first), sends a GCS HEARTBEAT
every wall second (every 50 ms until it hears the vehicle), and records what a ground station
observes: the simulated time (newest ``time_boot_ms``), HEARTBEAT mode / armed / system state and
their transitions, MISSION_CURRENT, MISSION_ITEM_REACHED, STATUSTEXT, position, landed state, GPS
fix, EKF flags, home and UTC.

Every wait is paced by the vehicle's own clock: it lasts a number of simulated seconds of the
newest ``time_boot_ms`` heard, and at least the wall time those take at the speed asked of the
vehicle.  A vehicle slowed by a busy host gets the same simulated time to answer as an idle one;
only a vehicle silent for :data:`SILENT_WALL_S` wall seconds ends a wait early.  Before every
request the station reads what the vehicle already sent (:meth:`Station.catch_up`): PX4 floods its
link for its first seconds, and a request's deadline counts from the vehicle's clock now, not from
a backlog's.
"""

from __future__ import annotations

import contextlib
import math
import socket
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

M = mavlink
NAN = float("nan")
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
#: wall s without a datagram from the vehicle after which a wait gives up (a vehicle that hung or died)
SILENT_WALL_S = 60.0
#: simulated s an answer to one request is waited for (PX4 SIH answers within 2 s of its clock)
ANSWER_S = 5.0
#: wall s reading a backlog may take before a request goes out anyway (a vehicle that sends faster
#: than the station reads; the idle vehicle of a pair piles up a minute of telemetry meanwhile)
CATCH_UP_WALL_S = 60.0
#: datagrams of a backlog that :meth:`Station.catch_up` parses at most (the newest)
BACKLOG = 1000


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
    """One ground station (sysid 255, compid 190) for one vehicle on ``port``; ``speed``: the
    simulated seconds per wall second asked of the vehicle (each wait lasts at least its simulated
    seconds divided by it, and at least ``min_wall_s``: a vehicle whose clock is the wall clock
    times its speed answers a busy host's requests late on that clock)."""

    def __init__(
        self, port: int, speed: float, remote: tuple[str, int] | None = None, min_wall_s: float = 0.0
    ):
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
        self.speed, self.min_wall_s = speed, min_wall_s
        self.heard = time.monotonic()  # wall time of the newest datagram

    def close(self) -> None:
        self.sock.close()

    # ------------------------------------------------------------------ receiving
    def pump(self, wall_s: float = 0.05) -> None:
        """Read for ``wall_s`` wall seconds (and send the GCS heartbeat when due)."""
        end = time.monotonic() + wall_s
        while True:
            self._read()
            if time.monotonic() >= end:
                return

    def catch_up(self) -> None:
        """Read what the vehicle has sent so far, until its socket is empty (at most
        :data:`CATCH_UP_WALL_S`).  Of a backlog longer than :data:`BACKLOG` datagrams (a vehicle
        nobody read for a while: the idle one of a pair) only the newest are parsed: the state
        they carry is the vehicle's now."""
        end = time.monotonic() + CATCH_UP_WALL_S
        self.sock.setblocking(False)
        try:
            while time.monotonic() < end:
                self._heartbeat()
                batch: deque[tuple[bytes, Any]] = deque(maxlen=BACKLOG)
                with contextlib.suppress(BlockingIOError):
                    while True:
                        batch.append(self.sock.recvfrom(65535))
                if not batch:
                    return
                for data, addr in batch:
                    self._take(data, addr)
        finally:
            self.sock.settimeout(0.02)

    def _read(self) -> bool:
        """Send the GCS heartbeat when due; read one datagram (False: none came)."""
        self._heartbeat()
        try:
            data, addr = self.sock.recvfrom(65535)
        except (TimeoutError, BlockingIOError):
            return False
        self._take(data, addr)
        return True

    def _heartbeat(self) -> None:
        """The GCS HEARTBEAT, every wall second; every 50 ms until the vehicle is heard (PX4 talks
        to the first peer that writes to it)."""
        now = time.monotonic()
        if self.addr is not None and now - self.last_hb_tx > (1.0 if self.target else 0.05):
            self.last_hb_tx = now
            self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))

    def _take(self, data: bytes, addr: Any) -> None:
        self.addr, self.heard = addr, time.monotonic()
        for m in self.mav.parse_buffer(data) or []:
            self._handle(m)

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

    def until(self, pred: Callable[[], bool], sim_s: float) -> bool:
        """Pump until ``pred()`` holds (True), or until ``sim_s`` simulated seconds have passed on
        the vehicle's clock (False; see the module docstring)."""
        self.catch_up()
        expired = self._deadline(sim_s)
        while not pred():
            if expired():
                self.catch_up()
                return pred()
            self.pump(0.02)
        return True

    def _deadline(self, sim_s: float) -> Callable[[], bool]:
        """Whether ``sim_s`` simulated seconds from now have passed on the vehicle's clock (and at
        least ``sim_s / speed`` and ``min_wall_s`` wall seconds), or the vehicle has been silent
        too long."""
        wall_end = time.monotonic() + max(sim_s / self.speed, self.min_wall_s)
        t_end = self.sim + sim_s if self.sim else None  # from the first clock heard, if none yet

        def expired() -> bool:
            nonlocal t_end
            now = time.monotonic()
            if t_end is None and self.sim:
                t_end = self.sim + sim_s
            late = t_end is not None and self.sim >= t_end and now >= wall_end
            return late or now - self.heard > SILENT_WALL_S

        return expired

    def wait_sim(self, sim_s: float) -> None:
        """Pump until ``sim_s`` more simulated seconds have passed on the vehicle's clock."""
        self.until(lambda: False, sim_s)

    def recv(
        self,
        mtype: str,
        sim_s: float = ANSWER_S,
        pred: Callable[[Any], bool] | None = None,
        fresh: bool = True,
    ) -> Any:
        """The first message of ``mtype`` (matching ``pred``) within ``sim_s`` simulated seconds, or
        None: from now on (``fresh``: what the vehicle sent before is read and dropped first), else
        from the oldest message in the inbox on."""
        if fresh:
            self.catch_up()
            self.inbox.clear()
        return self._first(lambda m: m.get_type() == mtype and (pred is None or pred(m)), sim_s)

    def _first(self, match: Callable[[Any], bool], sim_s: float) -> Any:
        """The first message in the inbox that ``match``es within ``sim_s`` simulated seconds (those
        before it are dropped, those after it stay), or None.  At the deadline what the vehicle has
        sent meanwhile is read too: the twin answers in the turn whose telemetry ends the wait."""
        expired = self._deadline(sim_s)
        while True:
            m = self._pop(match)
            if m is not None:
                return m
            if expired():
                self.catch_up()
                return self._pop(match)
            self.pump(0.02)

    def _pop(self, match: Callable[[Any], bool]) -> Any:
        for i, m in enumerate(self.inbox):
            if match(m):
                del self.inbox[: i + 1]
                return m
        self.inbox.clear()
        return None

    # ------------------------------------------------------------------ sending
    def send(self, msg: Any) -> None:
        if self.addr is not None:
            self.sock.sendto(msg.pack(self.mav), self.addr)

    def request(self, msg: Any) -> None:
        """Send ``msg`` once the station has read what the vehicle sent before (the inbox then holds
        only what came after it)."""
        self.catch_up()
        self.inbox.clear()
        self.send(msg)

    def command(
        self, cmd: int, *params: float, retries: int = 3, sim_s: float = ANSWER_S, second_s: float = 0.0
    ) -> int | None:
        """COMMAND_LONG; the result of its COMMAND_ACK (within ``sim_s`` simulated seconds a try),
        or None.  ``second_s``: wait that long for a second ACK and take it (PX4 sends two for
        DO_SET_MODE)."""
        p = [*params, *[0.0] * (7 - len(params))]
        for k in range(retries):
            self.request(M.MAVLink_command_long_message(self.target, 1, cmd, k, *p))
            ack = self.recv("COMMAND_ACK", sim_s, lambda a: a.command == cmd, fresh=False)
            if ack is not None:
                again = None
                if second_s:
                    again = self.recv("COMMAND_ACK", second_s, lambda a: a.command == cmd, fresh=False)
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
        self, name: str, value: float, ptype: int, sim_s: float = ANSWER_S, settle_s: float = 3.0
    ) -> list[Any]:
        """PARAM_SET; the PARAM_VALUEs of ``name`` (the echo first, within ``sim_s`` simulated
        seconds; then those within ``settle_s`` of the last one); the STATUSTEXTs meanwhile are in
        ``obs.texts``."""
        self.request(M.MAVLink_param_set_message(self.target, 1, name.encode(), value, ptype))
        out = []
        wait = sim_s
        while wait > 0:
            m = self.recv("PARAM_VALUE", wait, lambda v: v.param_id == name, fresh=False)
            if m is None:
                return out
            out.append(m)
            wait = settle_s
        return out

    def get_param(self, name: str, tries: int = 2) -> Any:
        for _ in range(tries):
            self.request(M.MAVLink_param_request_read_message(self.target, 1, name.encode(), -1))
            m = self.recv("PARAM_VALUE", ANSWER_S, lambda v: v.param_id == name, fresh=False)
            if m is not None:
                return m
        return None

    def upload(
        self, items: Sequence[Item], tries: int = 3, settle_s: float = 1.0
    ) -> tuple[int | None, list[str]]:
        """MISSION_COUNT, the items as asked for: (MISSION_ACK type or None, the request type of
        each item asked for).  After the final ACK, what answers an item sent twice (a vehicle
        that asked again before the first copy reached it: ArduPilot then sends MISSION_ACK ERROR)
        is read for ``settle_s`` simulated seconds and dropped, as a ground station drops it.
        Each request or ACK is waited for :data:`ANSWER_S` (twice that after an item: the vehicle
        asks again on its own clock); MISSION_COUNT is sent again (``tries`` in all) while nothing
        answers it."""
        types = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
        asked: list[str] = []
        seen: set[int] = set()
        m = None
        for _ in range(tries):
            self.request(M.MAVLink_mission_count_message(self.target, 1, len(items), 0))
            m = self._next_of(types, ANSWER_S)
            if m is not None:
                break
        while m is not None:
            if m.get_type() == "MISSION_ACK":
                stale = m.type == M.MAV_MISSION_ACCEPTED and items and not asked  # the last upload's, again
                if not stale and m.type != M.MAV_MISSION_INVALID_SEQUENCE:
                    self._drain(types, settle_s)
                    return m.type, asked
                # an item answered twice (the vehicle asked again meanwhile): ignored
            else:
                if m.seq not in seen:  # asked again (its answer came late on the vehicle's clock)
                    asked.append(m.get_type())
                    seen.add(m.seq)
                self._send_item(m.seq, items[m.seq])
            m = self._next_of(types, 2 * ANSWER_S)
        return None, asked

    def _drain(self, types: tuple[str, ...], sim_s: float) -> None:
        """Read ``sim_s`` simulated seconds (and ``sim_s / speed`` wall seconds, not ``min_wall_s``:
        the vehicle answers at once on its clock) and drop the messages of ``types`` meanwhile."""
        t_end, wall_end = self.sim + sim_s, time.monotonic() + sim_s / self.speed
        while self.sim < t_end or time.monotonic() < wall_end:
            if time.monotonic() - self.heard > SILENT_WALL_S:
                break
            self.pump(0.02)
        self.inbox[:] = [m for m in self.inbox if m.get_type() not in types]

    def _send_item(self, seq: int, it: Item) -> None:
        p = (it.p1, it.p2, it.p3, it.p4)
        self.send(
            M.MAVLink_mission_item_int_message(
                self.target, 1, seq, it.frame, it.command, 0, 1, *p, it.x, it.y, it.z, 0
            )
        )

    def _next_of(self, types: tuple[str, ...], sim_s: float) -> Any:
        """The next message of ``types`` within ``sim_s`` simulated seconds, or None."""
        return self._first(lambda m: m.get_type() in types, sim_s)

    def readback(self) -> list[Any] | None:
        """The stored mission, item by item (MISSION_REQUEST_LIST, MISSION_REQUEST_INT)."""
        c = self._ask(M.MAVLink_mission_request_list_message(self.target, 1, 0), "MISSION_COUNT")
        if c is None:
            return None
        out = []
        for seq in range(c.count):
            req = M.MAVLink_mission_request_int_message(self.target, 1, seq, 0)
            out.append(self._ask(req, "MISSION_ITEM_INT", lambda m, s=seq: m.seq == s))
        self.send(M.MAVLink_mission_ack_message(self.target, 1, 0, 0))
        return out

    def _ask(self, msg: Any, mtype: str, pred: Callable[[Any], bool] | None = None, tries: int = 3) -> Any:
        """``msg``, sent again (``tries`` in all) until a message of ``mtype`` (matching ``pred``)
        answers it within :data:`ANSWER_S`; None if none does."""
        for _ in range(tries):
            self.request(msg)
            m = self.recv(mtype, ANSWER_S, pred, fresh=False)
            if m is not None:
                return m
        return None

    def texts_since(self, t: float) -> list[str]:
        return [x for s, _sev, x in self.obs.texts if s >= t - 1e-6]


def same(a: float, b: float) -> bool:
    """Equal, NaN included."""
    return (math.isnan(a) and math.isnan(b)) or a == b
