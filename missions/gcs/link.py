"""One UDP endpoint per vehicle (we listen; the vehicle's first datagram tells us where to answer) and
the ground station that reads them all in one ``select`` loop and drives the open transactions."""

from __future__ import annotations

import contextlib
import errno
import math
import re
import socket
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uav_twin.missions.gcs.codec import SeqGaps
from uav_twin.twin.emulator.ports import usual_holder
from uav_twin.twin.model.errors import UavTwinError, VehicleFailureError

PROTOCOL_TIMEOUT_S = 1.5
PROTOCOL_RETRIES = 5
#: the shortest step timeout a measured round-trip time may bring (s): a step the vehicle answers later
#: is only sent twice
MIN_STEP_TIMEOUT_S = 0.2
#: the most retries per step a link measured lossy gets (each step fails with probability ``loss``)
MAX_STEP_RETRIES = 40
#: frames of the vehicle seen before their sequence gaps count as its loss (both ways alike)
MIN_FRAMES = 50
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
    restarts: int = 0  # whole transactions begun again (a mission upload from MISSION_COUNT)
    on_retry: Callable[[Link, str], None] | None = None  # told of each retry (the executor logs it)
    # measured on the protocol steps: smoothed round-trip time and its variation (s), steps answered
    # at the first try, and the tries that timed out of steps answered later (a step never answered may
    # be an outage, not loss); RFC 6298, a resent step is not timed (Karn's rule)
    srtt: float | None = None
    rttvar: float = 0.0
    steps_answered: int = 0
    steps_lost: int = 0
    #: the vehicle's frames lost on the way to us, from its sequence numbers (telemetry streams give
    #: hundreds a second: a young link's loss is known long before its steps say it)
    frames: SeqGaps = field(default_factory=SeqGaps)

    def retried(self, what: str) -> None:
        self.retries += 1
        if self.on_retry is not None:
            self.on_retry(self, what)

    def restarted(self, why: str) -> None:
        """A mission upload begun again from MISSION_COUNT after ``why`` (a retry, and a restart)."""
        self.restarts += 1
        self.retried(f"mission upload repeated from the start ({why})")

    def measured(self, rtt_s: float) -> None:
        """A step answered ``rtt_s`` after it was sent (first try)."""
        self.steps_answered += 1
        if self.srtt is None:
            self.srtt, self.rttvar = rtt_s, rtt_s / 2.0
        else:
            self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - rtt_s)
            self.srtt = 0.875 * self.srtt + 0.125 * rtt_s

    def lost(self, tries: int) -> None:
        """A step answered after ``tries`` timed-out tries."""
        self.steps_lost += tries

    def step_timeout(self) -> float:
        """How long a step waits for its answer: srtt + 4 rttvar once measured, between
        :data:`MIN_STEP_TIMEOUT_S` and the protocol's ``timeout_s`` (which it is until then)."""
        if self.srtt is None:
            return self.timeout_s
        return min(self.timeout_s, max(MIN_STEP_TIMEOUT_S, self.srtt + 4.0 * self.rttvar))

    def step_loss(self) -> float:
        """The measured probability that a step goes unanswered (Laplace-smoothed, at most 0.9)."""
        return min(0.9, (self.steps_lost + 1.0) / (self.steps_answered + self.steps_lost + 2.0))

    def step_retries(self) -> int:
        """Retries per step so that a step fails outright with probability about 1e-4 at the measured
        loss (one standard error above its estimate): at least :data:`PROTOCOL_RETRIES`, at most
        :data:`MAX_STEP_RETRIES`.  Before any step was answered: the loss's prior (one lost, one
        answered: 13 retries) for a vehicle heard from, the default for one never heard from (it is
        not lossy, it is not there)."""
        if not self.steps_answered and not self.rx_count:
            return PROTOCOL_RETRIES
        q, n = self.step_loss(), self.steps_answered + self.steps_lost
        if n:  # one standard error above the estimate: a young link's luck does not cut its retries
            q = min(0.9, q + math.sqrt(q * (1.0 - q) / (n + 2.0)))
        if self.frames.seen >= MIN_FRAMES:  # a step is lost when its request or its answer is
            q = max(q, min(0.9, 1.0 - (1.0 - self.frames.loss()) ** 2))
        need = math.ceil(math.log(1e-4) / math.log(q)) - 1
        return max(PROTOCOL_RETRIES, min(MAX_STEP_RETRIES, need))

    def send(self, msg: Any) -> None:
        if self.remote is None:
            return
        buf = msg.pack(
            self.mav
        )  # signed when signing is on for this link (twin.emulator.signing.enable_signing)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self.send_bytes(buf)

    def send_bytes(self, buf: bytes) -> None:
        """Send packed frames to the vehicle (nowhere before it was heard from)."""
        if self.remote is None:
            return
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
            holder = usual_holder(port)
            raise UavTwinError(
                f"udp port {port} is already in use ({holder + '; ' if holder else ''}stop the other "
                "client or pick another --base-port)"
            ) from None
        raise UavTwinError(f"cannot listen on udp {host}:{port}: {err.strerror}") from None
    sock.setblocking(False)
    mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)  # our sender (pack)
    return Link(index=index, host=host, port=port, sock=sock, mav=mav)
