"""What one vehicle does with a datagram it receives: parse it, filter and count its messages, and hand
each accepted one to the handler of its protocol (:class:`Dispatcher`).

Parsing is pymavlink's, robust: garbage, bad CRCs and truncated frames are dropped and counted
(``rx_bad``), as are messages for another system or component (``rx_wrong_target``) and, with signing
on, unsigned or wrongly signed ones (``rx_rejected``).  The link-level messages are answered here:
TIMESYNC (with the simulated time), HEARTBEAT (nothing to answer) and MAVLink FTP (:mod:`~.ftp`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from uav_twin.twin.emulator.link.ftp import FtpServer
from uav_twin.twin.emulator.link.telemetry import Telemetry
from uav_twin.twin.emulator.vehicle import Vehicle

M = mavlink
Handler = Callable[[Any, tuple[int, int]], None]  # handler(msg, partner (sysid, compid))


class Dispatcher:
    """Parses the datagrams of one vehicle (sysid, compid 1) and dispatches their messages.

    ``handlers``: MAVLink type name -> handler of the protocols; ``accepted(addr)`` is called for each
    accepted message (its sender is who answers go to), ``sync()`` before each handler runs (the
    vehicle is brought to the clock's time: everything is computed at its current simulated time).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        telemetry: Telemetry,
        handlers: dict[str, Handler],
        accepted: Callable[[tuple[str, int]], None],
        sync: Callable[[], None],
    ):
        self.v = vehicle
        self.sysid = vehicle.sysid
        self.telemetry = telemetry
        self.parser = M.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        self.parser.robust_parsing = True
        self._handlers: dict[str, Handler] = {
            **handlers,
            "TIMESYNC": self._on_timesync,
            "HEARTBEAT": self._on_heartbeat,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
        }
        self.ftp = FtpServer(vehicle.params, telemetry, vehicle.p.ftp_params)
        self._accepted = accepted
        self._sync = sync
        self.rx_messages = 0
        self.rx_bad = 0  # garbage, bad CRC, truncated frames
        self.rx_wrong_target = 0  # for another system or component
        self.rx_rejected = 0  # unsigned or wrongly signed (signing on)
        self.rx_errors = 0  # a handler failed on a field value (defensive)

    @property
    def rx_dropped(self) -> int:
        """Everything received and not acted on (bad + wrong target + rejected + errors)."""
        return self.rx_bad + self.rx_wrong_target + self.rx_rejected + self.rx_errors

    def on_datagram(self, data: bytes, addr: tuple[str, int]) -> bool:
        """Parse and handle one datagram from ``addr``; True when it held a message (the answers are
        in the telemetry queue then)."""
        msgs = self._parse(data)
        for msg in msgs:
            try:
                self._on_message(msg, addr)
            except Exception:  # pragma: no cover - defensive: a bad field value
                self.rx_errors += 1
        return bool(msgs)

    def _parse(self, data: bytes) -> list[Any]:
        """The messages of one datagram, in order (garbled or truncated frames counted in ``rx_bad``)."""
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
        return msgs

    def _on_message(self, msg: Any, addr: tuple[str, int]) -> None:
        """Count and filter one parsed message (bad, rejected, wrong target), then dispatch it."""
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
        self._accepted(addr)  # answer whoever last wrote to us
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        handler = self._handlers.get(mtype)
        if handler is not None:
            # everything is computed at the vehicle's current simulated time
            self._sync()
            handler(msg, partner)

    def _on_timesync(self, msg: Any, partner: tuple[int, int]) -> None:
        """TIMESYNC request (tc1 = 0): answered with the simulated time, ns."""
        if msg.tc1 == 0:
            self.telemetry.reply("timesync", int(self.v.t * 1e9), msg.ts1)

    def _on_ftp(self, msg: Any, partner: tuple[int, int]) -> None:
        """MAVLink FTP (:class:`~.ftp.FtpServer`): the parameter file where the personality serves it,
        else a NAK UnknownCommand for every request."""
        self.ftp.on_request(msg, partner)

    def _on_heartbeat(self, msg: Any, partner: tuple[int, int]) -> None:
        """A client's HEARTBEAT: nothing to answer (handling it syncs the vehicle, as any message)."""
