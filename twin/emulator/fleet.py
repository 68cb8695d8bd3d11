"""The fleet emulator: N MAVLink 2 vehicles on one clock, one thread, one selector.

::

    from uav_twin.twin.emulator.fleet import FleetEmulator
    with FleetEmulator(scenario, n_uavs=3, base_port=14540, speed=720.0) as fleet:
        ...  # vehicle i (sysid i+1) sends to 127.0.0.1:14540+i and answers whoever writes to it
        fleet.wait_day_end(timeout_s=300)

Each loop turn: wall-clock heartbeats (2 Hz), every vehicle advanced to the clock's simulated
time with its telemetry sampled on the simulated-time grid (exact state at each sample), then
the sockets are read (requests are answered in the same turn).  With ``speed=None`` ("max") the
clock is driven from one sample instant to the next as fast as the loop runs.
"""

from __future__ import annotations

import contextlib
import errno
import math
import queue
import selectors
import socket
import sys
import threading
import time
import traceback
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from uav_twin.twin.emulator.clock import SimClock
from uav_twin.twin.emulator.faults import VehicleFault
from uav_twin.twin.emulator.link import HEARTBEAT_PERIOD_S, VehicleLink
from uav_twin.twin.emulator.netem import LinkFaults
from uav_twin.twin.emulator.personality import personality
from uav_twin.twin.emulator.vehicle import Vehicle
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.geo import LocalFrame
from uav_twin.twin.model.scenario import Scenario

_MAX_STEP_S = 10.0  # max mode: never jump more than this much simulated time per turn
_TURN_BUDGET_S = 0.02  # wall: at most this long simulating before servicing I/O again
_IDLE_WAIT_S = 0.05


def _check_ports(base_port: int, vehicle_port_base: int, n: int) -> None:
    for port, what in ((base_port, "--base-port"), (vehicle_port_base, "vehicle port base")):
        if (port != 0 or what == "--base-port") and not 1 <= port <= 65535 - n:
            raise UavTwinError(f"{what}: {port} + {n} vehicles must stay within 1..65535")


def _check_indices(n: int, *named: tuple[str, set[int]]) -> None:
    """Every 0-based vehicle index of each (what, indices) is in 0..n-1; else one line naming it."""
    for what, idx in named:
        bad = sorted(i for i in idx if not 0 <= i < n)
        if bad:
            raise UavTwinError(f"{what}: vehicle index {bad[0]} out of range 0..{n - 1} (0-based)")


def _check_t0(t0_s: float) -> float:
    t0 = float(t0_s)
    if not (math.isfinite(t0) and t0 >= 0.0):
        raise UavTwinError(f"t0_s: expected simulated seconds since 00:00 (>= 0), got {t0_s!r}")
    return t0


def _initial_batteries(s: Scenario, n: int, initial_wh: float | Sequence[float] | None) -> list[float]:
    """Each vehicle's battery at the start, Wh (checked against the scenario's capacity)."""
    if initial_wh is None:
        return [float(s.battery.initial_wh)] * n
    values = (
        [float(initial_wh)] * n if isinstance(initial_wh, int | float) else [float(x) for x in initial_wh]
    )
    if len(values) != n:
        raise UavTwinError(f"initial_wh: expected one battery per vehicle ({n}), got {len(values)}")
    cap = s.battery.capacity_wh
    for i, e in enumerate(values):
        if not (math.isfinite(e) and 0.0 <= e <= cap):
            raise UavTwinError(f"initial_wh: vehicle {i}: expected 0 to {cap:g} Wh, got {e!r}")
    return values


class FleetEmulator:
    """N emulated UAVs.  See the module docstring; ``speed=None`` means as fast as possible.

    ``vehicle_port_base``: vehicle i binds ``vehicle_port_base + i`` (default
    ``base_port + 1000``; 0 = any free port).

    Faults and security, vehicle indices 0-based (sysid - 1):

    * ``link_faults``: a :class:`~twin.emulator.netem.LinkFaults` for every vehicle, or
      ``{index: LinkFaults}``; both directions of each impaired link get their own seeded
      :class:`~twin.emulator.netem.ImpairedLink` (``fault_seed``).  :meth:`unplug` / :meth:`set_link_down`
      silence a link for a while.
    * ``faults``: scheduled :class:`~twin.emulator.faults.VehicleFault` (battery capacity / failure,
      motor failure) applied at their exact simulated instant; :meth:`schedule_fault` at run time.
    * ``signing_key``: 32 bytes; every vehicle not in ``unsigned_uavs`` signs what it sends and
      rejects (and counts) unsigned or wrongly signed messages except HEARTBEAT / RADIO_STATUS.

    The vehicles and their start:

    * ``autopilot``: ``"px4"`` (default) or ``"ardupilot"``: the personality every vehicle has
      (:mod:`twin.emulator.personality`: identity, modes, mission protocol, parameters, as that autopilot);
    * ``t0_s``: the simulated time the day starts at (s since 00:00, e.g. to fly a window of a plan)
      and ``initial_wh``: each vehicle's battery then (one value for all, or one per vehicle;
      default the scenario's ``battery.initial_wh``);
    * ``params``: parameters set on every vehicle before it starts (name -> value, the autopilot's
      unit), e.g. ``{"COM_DISARM_PRFLT": -1}``;
    * ``timing``: ``"ideal"`` (default: moves take distance / speed, as the paper's model) or
      ``"autopilot"`` (plus the personality's spin-up, settling and landing start, as measured on its
      SITL build: :class:`twin.emulator.personality.Timing`);
    * ``first_uav``: this emulator is one shard of a larger fleet: its ``n_uavs`` vehicles are the
      fleet's ``first_uav`` .. ``first_uav + n_uavs - 1`` (sysid, home, ports and link-fault seeds as
      in the whole fleet); every index its methods and options take stays its own, 0-based.
    """

    def __init__(
        self,
        scenario: Scenario | None = None,
        n_uavs: int | None = None,
        base_port: int = 14540,
        speed: float | str | None = 720.0,
        bind: str = "127.0.0.1",
        start_paused: bool = False,
        vehicle_port_base: int | None = None,
        remote_host: str = "127.0.0.1",
        link_faults: LinkFaults | Mapping[int, LinkFaults] | None = None,
        fault_seed: int = 0,
        faults: Iterable[VehicleFault] = (),
        signing_key: bytes | None = None,
        unsigned_uavs: Iterable[int] = (),
        autopilot: str = "px4",
        t0_s: float = 0.0,
        initial_wh: float | Sequence[float] | None = None,
        params: Mapping[str, float] | None = None,
        timing: str = "ideal",
        first_uav: int = 0,
    ):
        self.scenario = scenario if scenario is not None else Scenario()
        n = self.scenario.fleet.n_uavs if n_uavs is None else int(n_uavs)
        if not 1 <= n <= 250:
            raise UavTwinError(f"--uavs: expected 1 to 250 vehicles, got {n}")
        self.n_uavs = n
        self.first_uav = int(first_uav)
        if not 0 <= self.first_uav <= 250 - n:
            raise UavTwinError(f"first_uav: expected 0 to {250 - n} for {n} vehicles, got {first_uav}")
        self.base_port = int(base_port) + self.first_uav
        self.vehicle_port_base = (
            self.base_port + 1000
            if vehicle_port_base is None
            else int(vehicle_port_base) + (self.first_uav if vehicle_port_base else 0)
        )
        _check_ports(self.base_port, self.vehicle_port_base, n)
        self.bind = bind
        self.remote_host = remote_host
        self.personality = personality(autopilot)
        self.t0_s = _check_t0(t0_s)
        self.clock = SimClock(
            self.scenario.site.date, speed, start_paused, t0=self.t0_s, timezone=self.scenario.site.timezone
        )
        self.frame = LocalFrame(self.scenario)
        batteries = _initial_batteries(self.scenario, n, initial_wh)
        p = self.personality
        self.vehicles: list[Vehicle] = [
            Vehicle(self.scenario, self.first_uav + i, self.t0_s, p, batteries[i], params or {}, timing)
            for i in range(n)
        ]
        if isinstance(link_faults, LinkFaults):
            self.link_faults: dict[int, LinkFaults] = dict.fromkeys(range(n), link_faults)
        else:
            self.link_faults = dict(link_faults or {})
        self.fault_seed = int(fault_seed)
        if signing_key is not None and len(signing_key) != 32:
            raise UavTwinError(f"signing key must be 32 bytes, got {len(signing_key)}")
        self.signing_key = signing_key
        self.unsigned_uavs = set(unsigned_uavs)
        self.faults = list(faults)
        _check_indices(
            n,
            ("link faults", set(self.link_faults)),
            ("--unsigned-uavs", self.unsigned_uavs),
            ("--fault", {f.uav for f in self.faults}),
        )
        for f in self.faults:
            self.vehicles[f.uav].schedule_fault(f.at_s, f.kind, f.value)
        self._fault_queue: queue.SimpleQueue[tuple[int, float | None, str, float]] = queue.SimpleQueue()
        self._fault_links: list[VehicleLink] = []  # links with link faults or ever unplugged
        self.links: list[VehicleLink] = []
        self.local_ports: list[int] = []
        self.error: BaseException | None = None
        #: when True nothing is sent (not even heartbeats) and nothing is counted: lets a
        #: client drain its sockets and compare its count with stats()["frames_sent"] exactly
        self.muted = False
        self.turns = 0
        self.max_turn_s = 0.0
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._sel: selectors.BaseSelector | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> FleetEmulator:
        """Bind every vehicle's socket and start the loop thread; returns when ready."""
        if self._thread is not None:
            return self
        if self.links:
            raise RuntimeError("a stopped FleetEmulator cannot be started again; make a new one")
        socks: list[socket.socket] = []
        try:
            for i, v in enumerate(self.vehicles):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(sock)
                port = 0 if self.vehicle_port_base == 0 else self.vehicle_port_base + i
                try:
                    sock.bind((self.bind, port))
                except OSError as err:
                    if err.errno == errno.EADDRINUSE:
                        raise UavTwinError(
                            f"port {port} ({self.bind}, vehicle {v.sysid}) is already in use: "
                            "pick another --base-port or stop the other twin"
                        ) from None
                    raise UavTwinError(
                        f"cannot bind {self.bind}:{port} for vehicle {v.sysid}: {err.strerror}"
                    ) from None
                sock.setblocking(False)
                for opt in (socket.SO_SNDBUF, socket.SO_RCVBUF):
                    with contextlib.suppress(OSError):
                        sock.setsockopt(socket.SOL_SOCKET, opt, 1 << 20)
                self.local_ports.append(sock.getsockname()[1])
                remote = (self.remote_host, self.base_port + i)
                link = VehicleLink(self, v, sock, remote, self.frame)
                lf = self.link_faults.get(i)
                if lf is not None and lf.active:
                    link.set_faults(lf, seed=self.fault_seed * 1000 + self.first_uav + i)
                    self._fault_links.append(link)
                if self.signing_key is not None and i not in self.unsigned_uavs:
                    link.enable_signing(self.signing_key, link_id=v.sysid & 0xFF)
                self.links.append(link)
        except BaseException:
            for sock in socks:
                sock.close()
            self.links.clear()
            self.local_ports.clear()
            raise
        self._sel = selectors.DefaultSelector()
        for link in self.links:
            self._sel.register(link.sock, selectors.EVENT_READ, link)
        self._thread = threading.Thread(target=self._run, name="uav-twin-fleet", daemon=True)
        self._thread.start()
        self._ready.wait(10.0)
        return self

    def stop(self) -> None:
        """Stop the loop and close the sockets (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10.0)
            self._thread = None
        if self._sel is not None:
            self._sel.close()
            self._sel = None
        for link in self.links:
            with contextlib.suppress(OSError):
                link.sock.close()

    def __enter__(self) -> FleetEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait_day_end(self, timeout_s: float | None = None) -> bool:
        """Block until simulated time >= n_hours * 3600 (True) or the timeout passes (False)."""
        end = self.scenario.fleet.n_hours * 3600.0
        deadline = math.inf if timeout_s is None else time.monotonic() + timeout_s
        while self.clock.now() < end:
            if time.monotonic() >= deadline or not self.running:
                return self.clock.now() >= end
            time.sleep(0.02)
        return True

    def wait_until(self, sim_t: float, timeout_s: float | None = None) -> bool:
        """Block until simulated time >= ``sim_t`` (True) or the timeout passes (False)."""
        deadline = math.inf if timeout_s is None else time.monotonic() + timeout_s
        while self.clock.now() < sim_t:
            if time.monotonic() >= deadline or not self.running:
                return False
            time.sleep(0.005)
        return True

    def set_muted(self, muted: bool) -> None:
        """Stop (True) or resume (False) all sending; see :attr:`muted`."""
        self.muted = bool(muted)

    def unplug(self, i: int, wall_s: float) -> None:
        """Silence vehicle ``i``'s link (nothing out, nothing in) for ``wall_s`` wall seconds."""
        self.set_link_down(i, True, wall_s)

    def set_link_down(self, i: int, down: bool, wall_s: float | None = None) -> None:
        """Unplug (True; for ``wall_s`` s, or until set back) or plug back (False) vehicle ``i``."""
        link = self.links[i]
        if link not in self._fault_links:
            self._fault_links.append(link)
        until = time.monotonic() + wall_s if down and wall_s is not None else 0.0
        link.set_down(down, until)

    def schedule_fault(self, i: int, kind: str, value: float = 0.0, at_s: float | None = None) -> None:
        """Inject a vehicle fault (see :mod:`twin.emulator.faults`) at simulated ``at_s`` (None: now), safely
        from any thread: the fleet loop applies it."""
        VehicleFault(i, 0.0 if at_s is None else at_s, kind, value)  # validates
        if not 0 <= i < self.n_uavs:
            raise UavTwinError(f"fault: vehicle index {i} out of range 0..{self.n_uavs - 1} (0-based)")
        self._fault_queue.put((i, at_s, kind, value))

    def stats(self) -> dict[str, Any]:
        """Counters since start: frames / datagrams / bytes sent, worst heartbeat gap (wall s),
        what was received and dropped (bad = garbage / bad CRC / truncated, wrong_target,
        rejected = unsigned or badly signed), link-fault losses, and ``vehicles``: one dict of
        counters per vehicle (:meth:`twin.emulator.link.VehicleLink.counters`)."""
        links = self.links
        per = [lk.counters() for lk in links]

        def tot(key: str) -> float:
            return float(sum(c[key] for c in per))

        return {
            "frames_sent": float(sum(lk.frames_sent for lk in links)),
            "datagrams_sent": float(sum(lk.datagrams_sent for lk in links)),
            "bytes_sent": float(sum(lk.bytes_sent for lk in links)),
            "rx_messages": float(sum(lk.rx_messages for lk in links)),
            "rx_dropped": float(sum(lk.rx_dropped for lk in links)),
            "rx_bad": tot("rx_bad"),
            "rx_wrong_target": tot("rx_wrong_target"),
            "rx_rejected": tot("rx_rejected"),
            "rx_errors": tot("rx_errors"),
            "cmd_refused": tot("cmd_refused"),
            "mission_refused": tot("mission_refused"),
            "tx_lost": tot("tx_link_dropped"),  # link faults: datagrams lost on the way
            "rx_lost": tot("rx_link_dropped"),
            "tx_unplugged": tot("tx_unplugged"),
            "rx_unplugged": tot("rx_unplugged"),
            "heartbeat_max_gap_s": max((lk.hb_max_gap for lk in links), default=0.0),
            "turns": float(self.turns),
            "max_turn_s": self.max_turn_s,
            "sim_s": self.clock.now(),
            "vehicles": per,
        }

    def describe(self) -> list[str]:
        """One line per vehicle: where it listens and where it sends."""
        out = []
        for i, link in enumerate(self.links):
            line = (
                f"UAV {link.sysid}: {self.personality.name}, sysid {link.sysid} compid 1, "
                f"listens on {self.bind}:{self.local_ports[i]}, "
                f"sends to {self.remote_host}:{self.base_port + i}"
            )
            if self.signing_key is not None:
                line += ", signed" if link.signed else ", UNSIGNED"
            lf = self.link_faults.get(i)
            if lf is not None and lf.active:
                line += ", link faults " + ",".join(
                    f"{k}={getattr(lf, k):g}"
                    for k in ("loss", "delay", "jitter", "duplicate", "reorder")
                    if getattr(lf, k)
                )
            for f in self.faults:
                if f.uav == i:
                    h, r = divmod(f.at_s, 3600.0)
                    what = f.kind if f.kind != "capacity" else f"capacity {100 * f.value:g} %"
                    line += f", fault {what} at {int(h):02d}:{int(r // 60):02d}:{r % 60:02.0f}"
            out.append(line)
        return out

    # ------------------------------------------------------------------ the loop
    def sync_vehicle(self, link: VehicleLink) -> None:
        """Bring one vehicle to the clock's time (before handling a request for it)."""
        self._advance_link(link, self.clock.now(), math.inf)

    def _advance_link(self, link: VehicleLink, t: float, deadline: float) -> bool:
        """Advance one vehicle to ``t`` emitting its samples; False if the wall budget ran out."""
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

    def _apply_queued_faults(self) -> None:
        while True:
            try:
                i, at_s, kind, value = self._fault_queue.get_nowait()
            except queue.Empty:
                return
            link = self.links[i]
            self.sync_vehicle(link)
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

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as err:  # pragma: no cover - reported, never silent
            self.error = err
            traceback.print_exc(file=sys.stderr)
        finally:
            self._ready.set()

    def _loop(self) -> None:
        clock = self.clock
        links = self.links
        sel = self._sel
        assert sel is not None
        hb_next = time.monotonic()
        wall_tick = 0.0
        self._ready.set()
        fault_links = self._fault_links
        fq = self._fault_queue
        while not self._stop.is_set():
            t_turn = time.monotonic()
            if not fq.empty():
                self._apply_queued_faults()
            if fault_links:
                for link in fault_links:
                    link.drain_faults(t_turn)
            if t_turn >= hb_next:
                for link in links:
                    link.send(link.heartbeat(t_turn))
                hb_next += HEARTBEAT_PERIOD_S
                if hb_next <= t_turn:
                    hb_next = t_turn + HEARTBEAT_PERIOD_S
            if clock.is_max and not clock.paused:
                nxt = min(link.next_due for link in links)
                now = clock.now()
                clock.advance_to(min(max(nxt, now), now + _MAX_STEP_S))
            t_sim = clock.now()
            deadline = t_turn + _TURN_BUDGET_S
            behind = False
            for link in links:
                if not self._advance_link(link, t_sim, deadline):
                    behind = True
            if t_turn - wall_tick >= 0.1:
                wall_tick = t_turn
                for link in links:
                    link.tick_wall(t_turn)
            # wait for input (or the next heartbeat / sample)
            now_w = time.monotonic()
            if behind or (clock.is_max and not clock.paused and not clock.at_limit):
                timeout = 0.0
            elif clock.at_limit:
                timeout = min(max(0.0, hb_next - now_w), 0.002)
            else:
                nxt = min(link.next_due for link in links)
                timeout = min(hb_next - now_w, clock.wall_until(nxt), _IDLE_WAIT_S)
                timeout = max(0.0, timeout)
            if fault_links and timeout > 0.0:  # wake up for the next delayed datagram
                for link in fault_links:
                    due = link.next_fault_due()
                    if due is not None:
                        timeout = max(0.0, min(timeout, due - now_w))
            for key, _mask in sel.select(timeout):
                link = key.data
                for _ in range(256):
                    try:
                        data, addr = link.sock.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break
                    link.receive(data, addr)
            self.turns += 1
            dt = time.monotonic() - t_turn
            if dt > self.max_turn_s:
                self.max_turn_s = dt
