"""A live view of the run: every vehicle's MAVLink mirrored to a ground station (``--gcs-out``).

:class:`GcsMirror` subscribes to the ground station's datagrams (:attr:`missions.gcs.GroundStation.
on_datagram`) and sends each, byte for byte, from one UDP socket to ``udp:HOST:PORT``: the vehicles'
own system and component ids, sequence numbers and signatures go through untouched, so QGroundControl
listening there shows every vehicle of the fleet under its own system id.  What that ground station
sends back is read in the same loop (:meth:`missions.gcs.GroundStation.add_reader`): with
``control`` each datagram goes on, as it came, to the vehicle its frames name (``target_system``; to
every vehicle when they name none); without, it is dropped and counted, and the run says so once.
"""

from __future__ import annotations

import contextlib
import socket
import sys
from typing import TYPE_CHECKING

from uav_twin.missions import gcs
from uav_twin.missions.summary import LOG_INFO, LOG_WARN
from uav_twin.twin.model.errors import UavTwinError

if TYPE_CHECKING:
    from uav_twin.missions.events import RunEvents

#: said once, the first time the ground station sends something and ``control`` is off
DROPPED = (
    "gcs-out: what the ground station at {addr} sends is dropped (it only watches); "
    "give --gcs-control to pass it on to the vehicles"
)


def frame_sysid(data: bytes) -> int:
    """The sender's system id in the first MAVLink 1/2 frame of ``data`` (0 when none)."""
    if len(data) >= 6 and data[0] == 0xFD:
        return data[5]
    if len(data) >= 4 and data[0] == 0xFE:
        return data[3]
    return 0


class GcsMirror:
    """Mirrors the vehicles' datagrams to the ground station at ``host``:``port``; what it sends back
    reaches them only with ``control``.  Counters: ``mirrored`` (datagrams sent to it), ``received``
    (datagrams from it), ``passed`` (of those, sent on to a vehicle) and ``dropped``."""

    def __init__(self, host: str, port: int, control: bool):
        try:
            info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
        except OSError as err:
            raise UavTwinError(
                f"--gcs-out udp:{host}:{port}: cannot resolve {host!r} ({err.strerror or err}); "
                "give an IP address such as 127.0.0.1"
            ) from None
        self.addr: tuple[str, int] = info[0][4][:2]
        self.label = f"{host}:{port}"
        self.control = control
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("0.0.0.0", 0))
        self.sock.setblocking(False)
        self.mirrored = self.received = self.passed = self.dropped = 0
        self._vehicle: dict[int, int] = {}  # a vehicle's system id -> its index
        self._station: gcs.GroundStation | None = None
        self._events: RunEvents | None = None
        self._bad = [0, 0]

    def attach(self, station: gcs.GroundStation, events: RunEvents) -> None:
        """Mirror ``station``'s datagrams from now on; ``events``: the run's, told once of the first
        datagram dropped."""
        station.on_datagram = self.datagram
        station.add_reader(self.sock, self.readable)
        self._station, self._events = station, events

    def datagram(self, i: int, data: bytes) -> None:
        """Vehicle ``i`` sent ``data``: to the ground station, as it came."""
        sysid = frame_sysid(data)
        if sysid:
            self._vehicle[sysid] = i
        self.mirrored += 1
        with contextlib.suppress(OSError):  # nobody listening there yet: the view just stays empty
            self.sock.sendto(data, self.addr)

    def readable(self) -> None:
        """What the ground station sent: on to the vehicles it names (``control``), else dropped."""
        while True:
            try:
                data, _ = self.sock.recvfrom(65536)
            except OSError:  # nothing more (or an ICMP error of an earlier send)
                return
            self.received += 1
            if not self.control:
                self.dropped += 1
                if self.dropped == 1 and self._events is not None:
                    self._events.event(LOG_WARN, DROPPED.format(addr=self.label))
                continue
            targets = self.targets(data)
            if not targets:
                self.dropped += 1
            for i in targets:
                self.passed += 1
                if self._station is not None:
                    self._station.send_raw(i, data)

    def targets(self, data: bytes) -> list[int]:
        """The vehicles the frames of ``data`` are for: the one each ``target_system`` names, every
        vehicle heard from when a frame names none (0 or no such field)."""
        frames: list = []
        gcs.decode_datagram(data, frames, self._bad)
        out: set[int] = set()
        for _t, _src, _comp, d in frames:
            target = d.get("target_system", 0)
            if target:
                if target in self._vehicle:
                    out.add(self._vehicle[target])
            else:
                out.update(self._vehicle.values())
        return sorted(out)

    def report(self) -> str:
        """One line: what was mirrored, what came back and where it went; logged to the run's events
        and printed unless the run is quiet."""
        back = f"{self.passed} passed on to the vehicles" if self.control else f"{self.dropped} dropped"
        text = (
            f"gcs-out: {self.mirrored} datagrams of {len(self._vehicle)} vehicles mirrored to {self.label}; "
            f"{self.received} from it, {back}"
        )
        if self._events is not None:
            self._events.event(LOG_INFO, text)
            if not self._events.quiet:
                print(text, file=sys.stderr)
        return text

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()


def open_mirror(address: tuple[str, int] | None, control: bool) -> GcsMirror | None:
    """The run's mirror to ``address`` (``--gcs-out``), or None when there is none."""
    return None if address is None else GcsMirror(address[0], address[1], control)
