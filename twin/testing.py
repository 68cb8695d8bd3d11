"""Small helpers for tests and benchmarks that drive the twin with real sockets.

* :func:`free_base_port` - a base port where both the client ports (base + i) and the
  vehicles' own ports (base + 1000 + i) are free right now, inside a given range.
* :func:`schedule_mission` - an hourly level schedule (0 ground, 1 serve, 2 charge) as
  MISSION_ITEM_INT tuples with "continue after land" (NAV_DELAY to each hour that changes).
* :class:`Gcs` - a minimal pymavlink ground station on one UDP port (``udpin`` style).
"""

from __future__ import annotations

import random
import socket
import time
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from twin.scenario import Scenario

M = mavlink


def _port_free(port: int) -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def free_base_port(n: int, lo: int = 20000, hi: int = 24999, offset: int = 1000, tries: int = 200) -> int:
    """A base in [lo, hi - offset - n] whose base+i and base+offset+i ports are free (UDP, loopback)."""
    rng = random.Random()
    top = hi - offset - n
    for _ in range(tries):
        base = rng.randint(lo, top)
        ports = [base + i for i in range(n)] + [base + offset + i for i in range(n)]
        if all(_port_free(p) for p in ports):
            return base
    raise RuntimeError(f"no free UDP ports for {n} vehicles in {lo}-{hi}")


def schedule_mission(s: Scenario, schedule: Sequence[int], start_level: int = 0) -> list[tuple]:
    """Mission items for an hourly schedule of levels; each tuple is
    (command, frame, p1, p2, p3, p4, x, y, z) for MISSION_ITEM_INT (x = y = 0: "here")."""
    heights = [h - s.levels.ground for h in s.heights]
    items: list[tuple] = []
    prev = start_level
    for hour, a in enumerate(schedule):
        if a == prev:
            continue
        items.append((M.MAV_CMD_NAV_DELAY, M.MAV_FRAME_MISSION, -1, hour, 0, 0, 0, 0, 0.0))
        if a == 0:
            items.append((M.MAV_CMD_NAV_LAND, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0, 0, 0, 0, 0, 0, 0.0))
        elif prev == 0:
            items.append(
                (M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0, 0, 0, 0, 0, 0, heights[a])
            )
        else:
            items.append(
                (M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0, 0, 0, 0, 0, 0, heights[a])
            )
        prev = a
    return items


class Gcs:
    """A pymavlink ground station listening on 127.0.0.1:``port`` (sysid 255, compid 190)."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190, target: int = 1):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.addr: tuple[str, int] | None = None
        self.target = target
        self.queue: list[Any] = []
        self.rx_frames = 0  # frames parsed so far (also those no caller asked for)

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> Gcs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(self, msg: Any) -> None:
        assert self.addr is not None, "no vehicle heard yet"
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def send_raw(self, data: bytes) -> None:
        assert self.addr is not None
        self.sock.sendto(data, self.addr)

    def poll(self) -> list[Any]:
        """Read what is waiting (at most ~50 ms); returns the parsed messages."""
        out: list[Any] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                break
            self.addr = addr
            msgs = self.mav.parse_buffer(data) or []
            self.rx_frames += len(msgs)
            out.extend(m for m in msgs if m.get_type() != "BAD_DATA")
            self.sock.settimeout(0.0)
        self.sock.settimeout(0.05)
        return out

    def recv(self, pred: Callable[[Any], bool], timeout: float = 5.0) -> Any:
        """The first message (queued or new) for which ``pred`` is true; TimeoutError otherwise."""
        deadline = time.monotonic() + timeout
        while True:
            for i, m in enumerate(self.queue):
                if pred(m):
                    del self.queue[i]
                    return m
            self.queue.clear()
            if time.monotonic() > deadline:
                raise TimeoutError("no matching message")
            self.queue = self.poll()

    def recv_type(self, mtype: str, timeout: float = 5.0, **match: Any) -> Any:
        def pred(m: Any) -> bool:
            return m.get_type() == mtype and all(getattr(m, k) == v for k, v in match.items())

        return self.recv(pred, timeout)

    def wait_heartbeat(self, timeout: float = 5.0) -> Any:
        return self.recv_type("HEARTBEAT", timeout)

    def command(self, cmd: int, *params: float, timeout: float = 2.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(M.MAVLink_command_long_message(self.target, 1, cmd, 0, *p))
        return self.recv_type("COMMAND_ACK", timeout, command=cmd).result

    def upload(self, items: Sequence[tuple], timeout: float = 5.0) -> int:
        """Upload (command, frame, p1..p4, x, y, z) tuples; returns the MISSION_ACK type."""
        self.send(M.MAVLink_mission_count_message(self.target, 1, len(items), 0))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.recv(
                lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), timeout
            )
            if m.get_type() == "MISSION_ACK":
                return m.type
            cmd, frame, p1, p2, p3, p4, x, y, z = items[m.seq]
            self.send(
                M.MAVLink_mission_item_int_message(
                    self.target, 1, m.seq, frame, cmd, 0, 1, p1, p2, p3, p4, x, y, z, 0
                )
            )
        raise TimeoutError("mission upload")
