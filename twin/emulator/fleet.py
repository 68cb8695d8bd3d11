"""The fleet emulator: N MAVLink 2 vehicles on one clock, one thread, one selector.

::

    from uav_twin.twin.emulator.fleet import FleetEmulator
    with FleetEmulator(scenario, n_uavs=3, base_port=14540, speed=720.0) as fleet:
        ...  # vehicle i (sysid i+1) sends to 127.0.0.1:14540+i and answers whoever writes to it
        fleet.wait_day_end(timeout_s=300)

:class:`FleetEmulator` checks its options, makes the vehicles and hosts their links (one UDP socket
each, :class:`twin.emulator.link.VehicleLink`, with its link faults and signing); the loop thread that
paces the clock and serves the sockets is :class:`twin.emulator.fleetloop.FleetLoop`, and what the
fleet reports about itself is :mod:`twin.emulator.fleetstats`.
"""

from __future__ import annotations

import contextlib
import errno
import math
import queue
import socket
import time
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from uav_twin.twin.emulator.clock import SimClock
from uav_twin.twin.emulator.faults import VehicleFault
from uav_twin.twin.emulator.fleetloop import FleetLoop, QueuedFault, advance_link
from uav_twin.twin.emulator.fleetstats import describe_link, fleet_stats
from uav_twin.twin.emulator.link import VehicleLink
from uav_twin.twin.emulator.netem import LinkFaults
from uav_twin.twin.emulator.personality import personality
from uav_twin.twin.emulator.ports import GCS_PORT, client_port
from uav_twin.twin.emulator.vehicle import Vehicle
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.geo import LocalFrame
from uav_twin.twin.model.scenario import Scenario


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


def _bind_socket(bind: str, port: int, sysid: int) -> socket.socket:
    """A non-blocking UDP socket bound to ``bind``:``port`` (0: any free port) with 1 MiB buffers, for
    vehicle ``sysid``; a port in use or refused is one line naming it."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((bind, port))
    except OSError as err:
        sock.close()
        if err.errno == errno.EADDRINUSE:
            raise UavTwinError(
                f"port {port} ({bind}, vehicle {sysid}) is already in use: "
                "pick another --base-port or stop the other twin"
            ) from None
        raise UavTwinError(f"cannot bind {bind}:{port} for vehicle {sysid}: {err.strerror}") from None
    sock.setblocking(False)
    for opt in (socket.SO_SNDBUF, socket.SO_RCVBUF):
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, opt, 1 << 20)
    return sock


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
      in the whole fleet); every index its methods and options take stays its own, 0-based;
    * ``avoid_ports``: ports the vehicles' client ports pass over besides 14550 (a ground station's).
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
        avoid_ports: Iterable[int] = (),
    ):
        self.scenario = scenario if scenario is not None else Scenario()
        n = self.scenario.fleet.n_uavs if n_uavs is None else int(n_uavs)
        if not 1 <= n <= 250:
            raise UavTwinError(f"--uavs: expected 1 to 250 vehicles, got {n}")
        self.n_uavs = n
        self._init_ports(first_uav, base_port, vehicle_port_base, bind, remote_host)
        self.avoid_ports = frozenset({GCS_PORT, *(int(p) for p in avoid_ports)})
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
        self._init_faults(link_faults, fault_seed, faults, signing_key, unsigned_uavs)
        self.links: list[VehicleLink] = []
        self.local_ports: list[int] = []
        #: when True nothing is sent (not even heartbeats) and nothing is counted: lets a
        #: client drain its sockets and compare its count with stats()["frames_sent"] exactly
        self.muted = False
        self._loop: FleetLoop | None = None

    def _init_ports(
        self, first_uav: int, base_port: int, vehicle_port_base: int | None, bind: str, remote_host: str
    ) -> None:
        """Where this shard's vehicles listen and send (checked)."""
        n = self.n_uavs
        self.first_uav = int(first_uav)
        if not 0 <= self.first_uav <= 250 - n:
            raise UavTwinError(f"first_uav: expected 0 to {250 - n} for {n} vehicles, got {first_uav}")
        self.client_base = int(base_port)  # the whole fleet's: vehicle k sends to client_port(base, k)
        self.base_port = int(base_port) + self.first_uav
        self.vehicle_port_base = (
            self.base_port + 1000
            if vehicle_port_base is None
            else int(vehicle_port_base) + (self.first_uav if vehicle_port_base else 0)
        )
        _check_ports(self.base_port, self.vehicle_port_base, n)
        self.bind = bind
        self.remote_host = remote_host

    def _init_faults(
        self,
        link_faults: LinkFaults | Mapping[int, LinkFaults] | None,
        fault_seed: int,
        faults: Iterable[VehicleFault],
        signing_key: bytes | None,
        unsigned_uavs: Iterable[int],
    ) -> None:
        """Link faults, scheduled vehicle faults (scheduled on their vehicles now) and signing (checked)."""
        n = self.n_uavs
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
        self._fault_queue: queue.SimpleQueue[QueuedFault] = queue.SimpleQueue()
        self._fault_links: list[VehicleLink] = []  # links with link faults or ever unplugged

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> FleetEmulator:
        """Bind every vehicle's socket and start the loop thread; returns when ready."""
        if self._loop is not None and self._loop.started:
            return self
        if self.links:
            raise RuntimeError("a stopped FleetEmulator cannot be started again; make a new one")
        socks: list[socket.socket] = []
        try:
            for i, v in enumerate(self.vehicles):
                port = 0 if self.vehicle_port_base == 0 else self.vehicle_port_base + i
                socks.append(_bind_socket(self.bind, port, v.sysid))
                self.local_ports.append(socks[-1].getsockname()[1])
                self.links.append(self._open_link(i, v, socks[-1]))
        except BaseException:
            for sock in socks:
                sock.close()
            self.links.clear()
            self.local_ports.clear()
            self._fault_links.clear()
            raise
        self._loop = FleetLoop(self.clock, self.links, self._fault_links, self._fault_queue)
        self._loop.start()
        return self

    def _open_link(self, i: int, v: Vehicle, sock: socket.socket) -> VehicleLink:
        """Vehicle ``i``'s link on ``sock``, with its link faults (seeded as in the whole fleet) and
        signing."""
        link = VehicleLink(self, v, sock, (self.remote_host, self.client_port(i)), self.frame)
        lf = self.link_faults.get(i)
        if lf is not None and lf.active:
            link.set_faults(lf, seed=self.fault_seed * 1000 + self.first_uav + i)
            self._fault_links.append(link)
        if self.signing_key is not None and i not in self.unsigned_uavs:
            link.enable_signing(self.signing_key, link_id=v.sysid & 0xFF)
        return link

    def stop(self) -> None:
        """Stop the loop and close the sockets (idempotent)."""
        if self._loop is not None:
            self._loop.stop()
        for link in self.links:
            with contextlib.suppress(OSError):
                link.sock.close()

    def __enter__(self) -> FleetEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._loop is not None and self._loop.running

    @property
    def error(self) -> BaseException | None:
        """What stopped the loop thread, if anything did (it is also printed to stderr)."""
        return self._loop.error if self._loop is not None else None

    @property
    def turns(self) -> int:
        """Loop turns so far."""
        return self._loop.turns if self._loop is not None else 0

    @property
    def max_turn_s(self) -> float:
        """The longest loop turn so far, wall s."""
        return self._loop.max_turn_s if self._loop is not None else 0.0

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

    # ------------------------------------------------------------------ link and vehicle faults, muting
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

    # ------------------------------------------------------------------ what the fleet reports
    def stats(self) -> dict[str, Any]:
        """Counters since start (:func:`twin.emulator.fleetstats.fleet_stats`): frames / datagrams / bytes
        sent, worst heartbeat gap (wall s), what was received and dropped (bad = garbage / bad CRC /
        truncated, wrong_target, rejected = unsigned or badly signed), link-fault losses, and
        ``vehicles``: one dict of counters per vehicle (:meth:`twin.emulator.link.VehicleLink.counters`)."""
        return fleet_stats(self.links, self.turns, self.max_turn_s, self.clock.now())

    def client_port(self, i: int) -> int:
        """The port this shard's vehicle ``i`` sends to (the whole fleet's numbering, 14550 passed over)."""
        return client_port(self.client_base, self.first_uav + i, self.avoid_ports)

    def describe(self) -> list[str]:
        """One line per vehicle: where it listens and where it sends."""
        return [
            describe_link(
                link,
                self.personality.name,
                f"{self.bind}:{self.local_ports[i]}",
                f"{self.remote_host}:{self.client_port(i)}",
                self.signing_key is not None,
                self.link_faults.get(i),
                [f for f in self.faults if f.uav == i],
            )
            for i, link in enumerate(self.links)
        ]

    # ------------------------------------------------------------------ the link's host
    def sync_vehicle(self, link: VehicleLink) -> None:
        """Bring one vehicle to the clock's time (before handling a request for it)."""
        advance_link(link, self.clock.now(), math.inf)
