"""One UDP endpoint per vehicle (we listen; the vehicle's first datagram tells us where to answer) and
the ground station that reads them all in one ``select`` loop and drives the open transactions."""

from __future__ import annotations

import contextlib
import errno
import re
import socket
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uav_twin.twin.errors import UavTwinError, VehicleFailureError

PROTOCOL_TIMEOUT_S = 1.5
PROTOCOL_RETRIES = 5
GCS_SYSID = 255
GCS_COMPID = 190


class LinkError(VehicleFailureError):
    """A vehicle did not answer (or not in time): a failing link or vehicle, exit status 3."""


def parse_url(url: str) -> tuple[str, int]:
    """``udpin://HOST:PORT``, ``udpin:HOST:PORT``, ``udp://HOST:PORT`` or ``udp://:PORT`` -> (host, port)."""
    m = re.fullmatch(r"(?:udpin|udp)(?::/{0,2}|://)\[?([^\]]*?)\]?:(\d{1,5})", url.strip())
    if not m:
        raise UavTwinError(
            f"--connect {url!r}: expected a UDP listen address like udpin://0.0.0.0:14540 "
            "or udpin:127.0.0.1:14540"
        )
    host, port = m.group(1) or "0.0.0.0", int(m.group(2))
    if not 0 < port < 65536:
        raise UavTwinError(f"--connect {url!r}: port {port} out of range 1..65535")
    return host, port


@dataclass
class Link:
    """One vehicle endpoint."""

    index: int
    host: str
    port: int
    sock: socket.socket
    mav: Any
    remote: tuple[str, int] | None = None
    sysid: int = 0
    compid: int = 0
    autopilot: int = 0  # HEARTBEAT.autopilot of the vehicle (MAV_AUTOPILOT)
    last_rx_wall: float = 0.0
    rx_count: int = 0
    bad: list[int] = field(default_factory=lambda: [0, 0])  # bad CRC, unknown id
    timeout_s: float = PROTOCOL_TIMEOUT_S  # per protocol step (transactions on this link default to it)
    retries: int = 0  # protocol retries (a step resent after its timeout, an item re-requested)
    on_retry: Callable[[Link, str], None] | None = None  # told of each retry (the executor logs it)

    def retried(self, what: str) -> None:
        self.retries += 1
        if self.on_retry is not None:
            self.on_retry(self, what)

    def send(self, msg: Any) -> None:
        if self.remote is None:
            return
        buf = msg.pack(self.mav)  # signed when signing is on for this link (twin.signing.enable_signing)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        with contextlib.suppress(OSError):  # a vanished vehicle shows up as silence, which is reported
            self.sock.sendto(buf, self.remote)


def open_link(index: int, host: str, port: int) -> Link:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    try:
        sock.bind((host, port))
    except OSError as err:
        sock.close()
        if err.errno == errno.EADDRINUSE:
            raise UavTwinError(
                f"udp port {port} is already in use (stop the other client or pick another port)"
            ) from None
        raise UavTwinError(f"cannot listen on udp {host}:{port}: {err.strerror}") from None
    sock.setblocking(False)
    mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)  # our sender (pack)
    return Link(index=index, host=host, port=port, sock=sock, mav=mav)
