"""The twin's link impairment (:mod:`twin.emulator.netem`) as a standalone UDP proxy, for any MAVLink peer.

``NetemProxy(listen_port, forward=(host, port), faults, seed)`` receives datagrams on
``listen_port`` (from a vehicle: a SITL autopilot or ``uav-twin twin`` pointed at it) and sends them,
impaired, to ``forward`` (the ground station); what comes back to the proxy's forwarding socket
goes, impaired the other way, to the address last heard on the listen port.  Each direction has
its own seeded :class:`~twin.emulator.netem.ImpairedLink` (seed and seed + 1), so the same seed loses,
delays, duplicates and reorders the same datagrams of the same sequence.  Delays are wall-clock.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import threading
import time
from dataclasses import dataclass

from uav_twin.twin.emulator.netem import ImpairedLink, LinkFaults, LinkStats
from uav_twin.twin.model.errors import UavTwinError


@dataclass(frozen=True)
class ProxyStats:
    """What each direction did: ``up`` listen side -> forward, ``down`` the way back."""

    up: LinkStats
    down: LinkStats
    unknown_peer: int  # datagrams from the forward side before anyone spoke on the listen port


class NetemProxy:
    """One impaired UDP relay between a listen port and a forward address (see the module doc)."""

    def __init__(
        self,
        listen_port: int,
        forward: tuple[str, int],
        faults: LinkFaults = LinkFaults(),
        seed: int = 0,
        listen_host: str = "127.0.0.1",
    ):
        try:
            self.forward = (socket.gethostbyname(forward[0]), int(forward[1]))
        except (OSError, ValueError):
            raise UavTwinError(f"--forward {forward[0]}:{forward[1]}: not a host and port") from None
        self._a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._a.bind((listen_host, int(listen_port)))
        except OSError as err:
            self._a.close()
            raise UavTwinError(
                f"--listen {listen_port}: cannot bind ({err.strerror}); choose a free port"
            ) from None
        self._b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._b.bind((listen_host, 0))
        for s in (self._a, self._b):
            s.setblocking(False)
        self.up = ImpairedLink(faults, seed=seed)
        self.down = ImpairedLink(faults, seed=seed + 1)
        self.peer: tuple[str, int] | None = None
        self.unknown_peer = 0
        self._stop = threading.Event()

    @property
    def listen_port(self) -> int:
        return int(self._a.getsockname()[1])

    @property
    def forwarding_address(self) -> tuple[str, int]:
        """The proxy's own address on the ground side (what the ground station sees and answers)."""
        host, port = self._b.getsockname()[:2]
        return str(host), int(port)

    def stats(self) -> ProxyStats:
        return ProxyStats(up=self.up.stats, down=self.down.stats, unknown_peer=self.unknown_peer)

    def stop(self) -> None:
        self._stop.set()

    def serve(self, until: float | None = None) -> None:
        """Relay until :meth:`stop` (or wall time ``until``); closes the sockets at the end."""
        sel = selectors.DefaultSelector()
        sel.register(self._a, selectors.EVENT_READ, "up")
        sel.register(self._b, selectors.EVENT_READ, "down")
        try:
            while not self._stop.is_set() and (until is None or time.monotonic() < until):
                now = time.monotonic()
                self._flush(now)
                nxt = [d for d in (self.up.next_due(), self.down.next_due()) if d is not None]
                timeout = max(0.0, min([0.1, *(d - now for d in nxt)]))
                for key, _ in sel.select(timeout):
                    self._drain(key.data)
        finally:
            sel.close()
            self._a.close()
            self._b.close()

    def _drain(self, way: str) -> None:
        sock = self._a if way == "up" else self._b
        for _ in range(256):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable from a peer not listening yet
                return
            now = time.monotonic()
            if way == "up":
                self.peer = addr
                self._send(self._b, self.forward, self.up.submit(data, now))
            elif self.peer is None:
                self.unknown_peer += 1
            else:
                self._send(self._a, self.peer, self.down.submit(data, now))

    def _flush(self, now: float) -> None:
        self._send(self._b, self.forward, self.up.due(now))
        if self.peer is not None:
            self._send(self._a, self.peer, self.down.due(now))

    @staticmethod
    def _send(sock: socket.socket, addr: tuple[str, int], frames: list[bytes]) -> None:
        for data in frames:
            with contextlib.suppress(OSError):  # a peer not listening: lost, as on a radio
                sock.sendto(data, addr)
