"""One vehicle's MAVLink 2 endpoint: the socket with its link faults and signing, receive and send.

A :class:`VehicleLink` owns the vehicle's UDP socket.  What clients send goes through the link
faults to the link's :class:`~.dispatch.Dispatcher` (``link.dispatch``: robust parsing, filtering and
counting), which hands each accepted message to the handler of its protocol, one object per protocol,
all owned by the link:

* :class:`~.mission.MissionProtocol` (``link.mission``): upload, download, clear, set current;
* :class:`~.params.ParamProtocol` (``link.params``): the parameter table;
* :class:`~.commands.CommandProtocol` (``link.commands``): COMMAND_LONG / COMMAND_INT / SET_MODE;
* :class:`~.telemetry.Telemetry` (``link.telemetry``) builds the vehicle's messages and
  queues the answers, and :class:`~.streams.StreamScheduler` (``link.streams``) says which
  stream is due when.

The link does no waiting of its own: the fleet loop (``twin.emulator.fleetloop``) calls
:meth:`VehicleLink.receive`, :meth:`VehicleLink.emit_due`, :meth:`VehicleLink.heartbeat` and
:meth:`VehicleLink.tick_wall`.
Stream intervals are in *simulated* time; the heartbeat is in wall-clock time (2 Hz) whatever the
speed, and so are link faults; the mission protocol's timers run on the vehicle's clock
(:mod:`~.mission`), checked at every :meth:`VehicleLink.tick_wall`.
"""

from __future__ import annotations

import socket
import time
from typing import Any, Protocol

from uav_twin.twin.emulator.clock import SimClock
from uav_twin.twin.emulator.link.commands import CommandProtocol
from uav_twin.twin.emulator.link.dispatch import Dispatcher
from uav_twin.twin.emulator.link.mission import MissionProtocol
from uav_twin.twin.emulator.link.params import ParamProtocol
from uav_twin.twin.emulator.link.streams import StreamScheduler
from uav_twin.twin.emulator.link.telemetry import Telemetry
from uav_twin.twin.emulator.mavcodec import FrameWriter
from uav_twin.twin.emulator.netem import ImpairedLink, LinkFaults
from uav_twin.twin.emulator.signing import enable_signing, signing_stats
from uav_twin.twin.emulator.vehicle import Vehicle
from uav_twin.twin.model.geo import LocalFrame

HEARTBEAT_PERIOD_S = 0.5  # wall clock


class FleetHost(Protocol):
    """What a vehicle link needs of the fleet that runs it (:class:`twin.emulator.fleet.FleetEmulator`)."""

    clock: SimClock
    muted: bool

    def sync_vehicle(self, link: VehicleLink) -> None: ...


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
        self.remote = remote  # (host, port) answers go to: whoever wrote last
        self.sysid = vehicle.sysid
        self.w = FrameWriter(self.sysid, 1)
        # the protocols
        self.telemetry = Telemetry(vehicle, self.w, fleet.clock, frame)
        self.streams = StreamScheduler(vehicle, self.telemetry)
        self.params = ParamProtocol(vehicle, self.telemetry)
        self.mission = MissionProtocol(vehicle, self.telemetry, frame, fleet.clock)
        self.commands = CommandProtocol(
            vehicle, self.telemetry, self.streams, self.params, fleet.clock, self.heartbeat
        )
        handlers = {**self.commands.handlers(), **self.params.handlers(), **self.mission.handlers()}
        self.dispatch = Dispatcher(
            vehicle, self.telemetry, handlers, self._answer_to, lambda: fleet.sync_vehicle(self)
        )
        # counters
        self.bytes_sent = 0
        self.frames_sent = 0
        self.datagrams_sent = 0
        # link faults and "unplugging" (twin.emulator.netem; wall-clock times)
        self.tx_fault: ImpairedLink | None = None
        self.rx_fault: ImpairedLink | None = None
        self.down = False  # unplugged: nothing goes out or comes in
        self.down_until = 0.0  # wall time when an unplug(..., wall_s) ends; 0 = none
        self.impaired = False  # any of the above: send/receive take the slow path
        self.tx_unplugged = 0  # datagrams not sent / not received while unplugged
        self.rx_unplugged = 0
        self.signed = False
        self.last_heartbeat_wall = 0.0
        self.hb_max_gap = 0.0  # wall s

    @property
    def rx_dropped(self) -> int:
        """Everything received and not acted on (bad + wrong target + rejected + errors)."""
        return self.dispatch.rx_dropped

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
        enable_signing(self.dispatch.parser, key, link_id, sign_outgoing=False)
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
        """Deliver the delayed datagrams due by wall time ``now`` (both ways); end an unplug that is over."""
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

    def counters(self) -> dict[str, Any]:
        """This vehicle's counters (one entry of ``fleet.stats()["vehicles"]``)."""
        rx = self.dispatch
        out: dict[str, Any] = {
            "sysid": self.sysid,
            "frames_sent": self.frames_sent,
            "datagrams_sent": self.datagrams_sent,
            "rx_messages": rx.rx_messages,
            "rx_dropped": rx.rx_dropped,
            "rx_bad": rx.rx_bad,
            "rx_wrong_target": rx.rx_wrong_target,
            "rx_rejected": rx.rx_rejected,
            "rx_errors": rx.rx_errors,
            "cmd_refused": self.commands.refused,
            "mission_refused": self.mission.refused,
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
            sg = signing_stats(rx.parser)
            out["sig_good"] = sg["good"]
            out["sig_bad"] = sg["bad"]
            out["sig_unsigned_accepted"] = sg["unsigned_accepted"]
        return out

    # ------------------------------------------------------------------ sending
    def send(self, frames: list[bytes] | bytes) -> None:
        """One datagram of ``frames``, through the link faults (nothing while muted or unplugged)."""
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
        """A HEARTBEAT frame at wall time ``wall_now`` (s), which also tracks the worst gap."""
        if self.last_heartbeat_wall:
            self.hb_max_gap = max(self.hb_max_gap, wall_now - self.last_heartbeat_wall)
        self.last_heartbeat_wall = wall_now
        return self.telemetry.heartbeat()

    def flush_events(self) -> None:
        """Turn the vehicle's outbox into frames (sent with the next datagram)."""
        self.telemetry.flush_events()

    def flush_pending(self) -> None:
        """Send the queued frames now, as one datagram."""
        if self.telemetry.queue:
            self.send(self.telemetry.take())

    # ------------------------------------------------------------------ streams
    @property
    def next_due(self) -> float:
        """Simulated time (s) of the next stream sample."""
        return self.streams.next_due

    def regrid(self, t: float) -> None:
        """A vertical move started or ended at simulated ``t``: default-rate streams sample now."""
        self.streams.regrid(t)

    def emit_due(self, t: float) -> None:
        """Send every stream due at (or before) simulated time ``t``; state is the vehicle's now."""
        frames = self.telemetry.take()
        frames.extend(self.streams.sample(t))
        self.send(frames)

    # ------------------------------------------------------------------ receiving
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

    def on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        """Parse and handle one datagram from ``addr`` (:class:`~.dispatch.Dispatcher`), then send the
        answers as one datagram."""
        if self.dispatch.on_datagram(data, addr):
            self.flush_events()
            self.flush_pending()

    def _answer_to(self, addr: tuple[str, int]) -> None:
        """Answers go to ``addr`` from now on (whoever last wrote to the vehicle)."""
        self.remote = addr

    def tick_wall(self, wall_now: float) -> None:
        """The mission protocol's timers (requests asked again, uploads given up) at wall time
        ``wall_now`` (s)."""
        if self.mission.tick(wall_now):
            self.flush_pending()
