"""The fleet's one thread: the loop that paces the clock, advances every vehicle and serves the sockets.

Each turn: queued faults applied, delayed datagrams of impaired links delivered, wall-clock heartbeats
(2 Hz), every vehicle advanced to the clock's simulated time with its telemetry sampled on the
simulated-time grid (exact state at each sample, :func:`advance_link`), mission-upload retries (wall
clock), then the sockets are read (requests are answered in the same turn).  With ``speed=None``
("max") the clock is driven from one sample instant to the next as fast as the loop runs.
"""

from __future__ import annotations

import math
import queue
import selectors
import sys
import threading
import time
import traceback

from uav_twin.twin.emulator.clock import SimClock
from uav_twin.twin.emulator.link import HEARTBEAT_PERIOD_S, VehicleLink

_MAX_STEP_S = 10.0  # max mode: never jump more than this much simulated time per turn
_TURN_BUDGET_S = 0.02  # wall: at most this long simulating before servicing I/O again
_IDLE_WAIT_S = 0.05
_WALL_TICK_S = 0.02  # wall: the mission protocol's timers are checked this often
#: a fault to apply: (vehicle index, simulated s or None: now, kind, value)
QueuedFault = tuple[int, float | None, str, float]


def advance_link(link: VehicleLink, t: float, deadline: float) -> bool:
    """Advance one vehicle to simulated ``t`` emitting its samples and events at their instants;
    False if wall time ``deadline`` (monotonic s) passed first."""
    v = link.v
    eps = 1e-9
    n = 0
    while True:
        due = link.next_due
        target = due if due < t else t
        if v.t < target - eps:
            v.advance(target, stop_on_rate=True)
        if v.outbox:
            link.flush_events()
        if v.rate_changed:
            v.rate_changed = False
            link.regrid(v.t)
            continue
        if link.next_due <= v.t + eps:
            link.emit_due(v.t)
            n += 1
            if n % 8 == 0 and time.monotonic() > deadline:
                link.flush_pending()
                return False
            continue
        if v.t >= t - eps:
            break
    link.flush_pending()
    return True


class FleetLoop:
    """The loop thread of a fleet's ``links`` on ``clock``.

    ``fault_links``: the links with link faults or ever unplugged (the fleet adds to it);
    ``fault_queue``: vehicle faults to apply, put there from any thread.  ``turns``, ``max_turn_s``
    (wall s) count the turns; ``error`` is what stopped the loop, if anything did.
    """

    def __init__(
        self,
        clock: SimClock,
        links: list[VehicleLink],
        fault_links: list[VehicleLink],
        fault_queue: queue.SimpleQueue[QueuedFault],
    ):
        self.clock = clock
        self.links = links
        self.fault_links = fault_links
        self.fault_queue = fault_queue
        self.turns = 0
        self.max_turn_s = 0.0
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._sel: selectors.BaseSelector | None = None
        self._hb_next = 0.0  # wall time of the next heartbeats
        self._wall_tick = 0.0  # wall time of the last wall-clock tick

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Register the sockets and start the thread; returns when the loop runs."""
        self._sel = selectors.DefaultSelector()
        for link in self.links:
            self._sel.register(link.sock, selectors.EVENT_READ, link)
        self._thread = threading.Thread(target=self._run, name="uav-twin-fleet", daemon=True)
        self._thread.start()
        self._ready.wait(10.0)

    def stop(self) -> None:
        """Stop the thread and close the selector (idempotent; the sockets stay the fleet's)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10.0)
            self._thread = None
        if self._sel is not None:
            self._sel.close()
            self._sel = None

    @property
    def started(self) -> bool:
        """Started and not stopped (the thread may have ended on an error)."""
        return self._thread is not None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as err:  # pragma: no cover - reported, never silent
            self.error = err
            traceback.print_exc(file=sys.stderr)
        finally:
            self._ready.set()

    # ------------------------------------------------------------------ the turns
    def _loop(self) -> None:
        self._hb_next = time.monotonic()
        self._wall_tick = 0.0
        self._ready.set()
        while not self._stop.is_set():
            t_turn = time.monotonic()
            self._turn(t_turn)
            self.turns += 1
            dt = time.monotonic() - t_turn
            if dt > self.max_turn_s:
                self.max_turn_s = dt

    def _turn(self, t_turn: float) -> None:
        """One turn at wall time ``t_turn``: faults, heartbeats, the vehicles to the clock's time,
        wall-clock ticks, then the sockets (waiting for input, the next heartbeat or sample)."""
        if not self.fault_queue.empty():
            self._apply_queued_faults()
        for link in self.fault_links:
            link.drain_faults(t_turn)
        self._heartbeats(t_turn)
        behind = self._simulate(t_turn)
        if t_turn - self._wall_tick >= _WALL_TICK_S:
            self._wall_tick = t_turn
            for link in self.links:
                link.tick_wall(t_turn)
        self._receive(self._wait_s(behind))

    def _heartbeats(self, t_turn: float) -> None:
        """Every vehicle's HEARTBEAT when one is due (wall clock, 2 Hz; never a burst to catch up)."""
        if t_turn < self._hb_next:
            return
        for link in self.links:
            link.send(link.heartbeat(t_turn))
        self._hb_next += HEARTBEAT_PERIOD_S
        if self._hb_next <= t_turn:
            self._hb_next = t_turn + HEARTBEAT_PERIOD_S

    def _simulate(self, t_turn: float) -> bool:
        """Drive a max-speed clock to the next sample instant, then advance every vehicle to the
        clock's time; True when the turn's wall budget ran out first (the loop is behind)."""
        clock = self.clock
        if clock.is_max and not clock.paused:
            nxt = min(link.next_due for link in self.links)
            now = clock.now()
            clock.advance_to(min(max(nxt, now), now + _MAX_STEP_S))
        t_sim = clock.now()
        deadline = t_turn + _TURN_BUDGET_S
        behind = False
        for link in self.links:
            if not advance_link(link, t_sim, deadline):
                behind = True
        return behind

    def _wait_s(self, behind: bool) -> float:
        """How long the next select may wait, wall s: until the next heartbeat, sample or delayed
        datagram; 0 while behind or driving a max-speed clock."""
        clock = self.clock
        now_w = time.monotonic()
        if behind or (clock.is_max and not clock.paused and not clock.at_limit):
            timeout = 0.0
        elif clock.at_limit:
            timeout = min(max(0.0, self._hb_next - now_w), 0.002)
        else:
            nxt = min(link.next_due for link in self.links)
            timeout = min(self._hb_next - now_w, clock.wall_until(nxt), _IDLE_WAIT_S)
            timeout = max(0.0, timeout)
        if self.fault_links and timeout > 0.0:  # wake up for the next delayed datagram
            for link in self.fault_links:
                due = link.next_fault_due()
                if due is not None:
                    timeout = max(0.0, min(timeout, due - now_w))
        return timeout

    def _receive(self, timeout: float) -> None:
        """Wait up to ``timeout`` wall s for input, then read every readable socket (256 datagrams
        at most each)."""
        assert self._sel is not None
        for key, _mask in self._sel.select(timeout):
            link = key.data
            for _ in range(256):
                try:
                    data, addr = link.sock.recvfrom(65535)
                except OSError:  # nothing more to read (BlockingIOError) or a failed read
                    break
                link.receive(data, addr)

    def _apply_queued_faults(self) -> None:
        """Apply (or schedule) each queued fault at its vehicle's current time; send what it says."""
        while True:
            try:
                i, at_s, kind, value = self.fault_queue.get_nowait()
            except queue.Empty:
                return
            link = self.links[i]
            advance_link(link, self.clock.now(), math.inf)
            v = link.v
            if at_s is None or at_s <= v.t:
                v.inject(kind, value)
            else:
                v.schedule_fault(at_s, kind, value)
            if v.rate_changed:
                v.rate_changed = False
                link.regrid(v.t)
            link.flush_events()
            link.flush_pending()
