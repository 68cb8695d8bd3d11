"""The ground station: every vehicle link read in one ``select`` loop, each message handed to the
link's open transaction and to the caller."""

from __future__ import annotations

import contextlib
import select
import time
from collections.abc import Callable, Iterable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uav_twin.missions.gcs.codec import Msg, MsgType, decode_datagram
from uav_twin.missions.gcs.link import Link, open_link
from uav_twin.missions.gcs.transaction import Transaction

OUTAGE_S = 1.0  # wall s of silence after which a link's frame count starts again (an outage, not loss)


def _is_vehicle(hb: dict[str, Any]) -> bool:
    """A HEARTBEAT from an autopilot (not a ground station, camera or gimbal)."""
    return hb["type"] != mavlink.MAV_TYPE_GCS and hb["autopilot"] != mavlink.MAV_AUTOPILOT_INVALID


class GroundStation:
    """All vehicle links and their open transactions, driven by :meth:`poll`."""

    def __init__(self, links: list[Link]):
        self.links = links
        self._by_fd = {lk.sock.fileno(): lk for lk in links}
        self._fds = list(self._by_fd)
        self.transactions: dict[int, Transaction] = {}
        self.on_message: Callable[[Link, MsgType, dict[str, Any]], None] | None = None
        #: every datagram a vehicle sent, as it came (vehicle index, bytes), before it is decoded
        self.on_datagram: Callable[[int, bytes], None] | None = None
        self._readers: dict[int, Callable[[], None]] = {}  # other sockets read in the loop: fd -> reader
        self.hb = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
        )
        self._last_hb = 0.0

    @classmethod
    def listen(cls, endpoints: Iterable[tuple[str, int]]) -> GroundStation:
        links: list[Link] = []
        try:
            for i, (host, port) in enumerate(endpoints):
                links.append(open_link(i, host, port))
        except BaseException:
            for lk in links:
                lk.sock.close()
            raise
        return cls(links)

    def add_reader(self, sock: Any, read: Callable[[], None]) -> None:
        """Read ``sock`` in the same loop: ``read()`` is called whenever it is readable."""
        self._readers[sock.fileno()] = read
        self._fds.append(sock.fileno())

    def send_raw(self, i: int, data: bytes) -> None:
        """Send ``data`` (whole MAVLink frames, as they are) to vehicle ``i``."""
        self.links[i].send_bytes(data)

    def close(self) -> None:
        for lk in self.links:
            with contextlib.suppress(OSError):
                lk.sock.close()

    def __enter__(self) -> GroundStation:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def begin(self, tx: Transaction) -> Transaction:
        self.transactions[tx.link.index] = tx
        tx.start()
        return tx

    def poll(self, timeout_s: float = 0.05, max_datagrams: int = 64) -> int:
        """Read what has arrived (waiting up to ``timeout_s``), dispatch it; returns messages handled.

        At most ``max_datagrams`` per link per call, so the caller keeps control of a busy stream.
        ``on_message(link, msgtype, fields)`` is called for every message, in arrival order per link.
        """
        n = 0
        try:
            ready, _, _ = select.select(self._fds, [], [], timeout_s)
        except (OSError, ValueError):
            return 0
        now = time.monotonic()
        handler = self.on_message
        decoded: list = []
        seqs: list[int] = []
        for fd in ready:
            lk = self._by_fd.get(fd)
            if lk is None:
                self._readers[fd]()
                continue
            sock = lk.sock
            n0 = n
            tx = self.transactions.get(lk.index)
            for _ in range(max_datagrams):
                try:
                    data, addr = sock.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                lk.remote = addr
                if self.on_datagram is not None:
                    self.on_datagram(lk.index, data)
                decoded.clear()
                seqs.clear()
                decode_datagram(data, decoded, lk.bad, seqs)
                if not decoded:
                    continue
                if now - lk.last_rx_wall > OUTAGE_S:
                    lk.frames.forget()
                lk.last_rx_wall = now
                for (t, src, comp, d), seq in zip(decoded, seqs, strict=True):
                    if not lk.sysid and t.msgid == 0 and _is_vehicle(d):
                        lk.sysid, lk.compid, lk.autopilot = src, comp, d["autopilot"]
                    if src == lk.sysid and comp == lk.compid:
                        lk.frames.add(seq)
                    n += 1
                    if tx is not None and not tx.done:
                        tx.on_message(Msg(t, d, src, comp))
                    if handler is not None:
                        handler(lk, t, d)
            lk.rx_count += n - n0
        for tx in list(self.transactions.values()):
            tx.tick(now)
        if now - self._last_hb >= 1.0:
            self._last_hb = now
            for lk in self.links:
                lk.send(self.hb)
        return n

    def run_all(self, txs: list[Transaction], deadline_s: float = 60.0) -> None:
        """Start every transaction (one per link) and poll until all are done."""
        for tx in txs:
            self.begin(tx)
        end = time.monotonic() + deadline_s
        while not all(tx.done for tx in txs):
            self.poll(0.02)
            if time.monotonic() > end:
                for tx in txs:
                    if not tx.done:
                        tx.fail("transaction deadline passed")
        for tx in txs:
            self.transactions.pop(tx.link.index, None)

    def wait_heartbeats(self, timeout_s: float) -> list[Link]:
        """Poll until every link has a vehicle (HEARTBEAT seen); returns the links still silent."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if all(lk.sysid for lk in self.links):
                return []
            self.poll(0.05)
        return [lk for lk in self.links if not lk.sysid]
