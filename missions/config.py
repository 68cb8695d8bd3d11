"""The configuration of a run (``uav-twin run``): frozen, validated when built, its defaults here only.

:class:`RunConfig` holds what a run is asked to do: the vehicles' speed and ports, the flown window, and
one sub-config per concern (:class:`LinkConfig`, :class:`FaultConfig`, :class:`SitlConfig`,
:class:`TwinConfig`, :class:`OutputConfig`).  Building any of them checks its values and raises
:class:`UavTwinError`, one line naming the flag and what it accepts, so every caller (the CLI, benches,
sweeps, tests) gets the same checks; :meth:`RunConfig.check_plan` checks what needs the plan's fleet.
The CLI's defaults are these classes' field defaults.  What is not configuration (a stop request, the
re-planner) is given to :func:`missions.executor.run_plan` beside it.
"""

from __future__ import annotations

import re
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

from uav_twin.twin.emulator.ports import GCS_PORT
from uav_twin.twin.model.errors import UavTwinError

if TYPE_CHECKING:
    from uav_twin.missions.plan import Plan
    from uav_twin.twin.emulator.faults import VehicleFault
    from uav_twin.twin.emulator.netem import LinkFaults
    from uav_twin.twin.model.scenario import Scenario

BRINGUP_WALL_S = 8.0  # wall s the bring-up, upload and start may take (over a clean loopback link)
TWIN_AUTOPILOTS = ("px4", "ardupilot")
TWIN_TIMINGS = ("ideal", "autopilot")
SITL_AUTOPILOTS = ("ardupilot", "px4")
ON_STOP = ("land", "hold")
MAX_SHARDS = 16
ENERGY_TOL_FRAC = 0.10  # the vehicle's measured consumption may part from the model's by this share


def parse_gcs_out(value: str) -> tuple[str, int]:
    """``--gcs-out udp:HOST:PORT`` -> (host, port); one line naming it and the fix if not."""
    m = re.fullmatch(r"udp:(?://)?([^:/\s]+):(\d{1,5})", value.strip())
    if not m:
        raise UavTwinError(
            f"--gcs-out {value!r}: expected udp:HOST:PORT, e.g. udp:127.0.0.1:{GCS_PORT} (QGroundControl)"
        )
    port = int(m.group(2))
    if not 1 <= port <= 65535:
        raise UavTwinError(
            f"--gcs-out {value!r}: port {port} out of range 1..65535 (QGroundControl: {GCS_PORT})"
        )
    return m.group(1), port


def _set(obj: object, name: str, value: object) -> None:
    """Normalise a field of a frozen config in ``__post_init__`` (a list given: a tuple)."""
    object.__setattr__(obj, name, value)


def _choice(flag: str, value: object, names: tuple[str, ...]) -> None:
    if value not in names:
        raise UavTwinError(f"{flag}: expected {' or '.join(names)}, got {value!r}")


@dataclass(frozen=True)
class LinkConfig:
    """The ground station's links: protocol timing, retries, silences, signing."""

    protocol_timeout_s: float = 1.5  # wall s per mission / command protocol step, at most (the protocol's)
    upload_attempts: int = 3  # whole mission uploads per vehicle at least (then until the deadline)
    upload_deadline_s: float | None = None  # per vehicle, wall s; None: from its mission and its link
    answer_timeout_s: float = 15.0  # wall s: a vehicle that sends no HEARTBEAT in this long never answered
    silent_s: float = 3.0  # wall s of heartbeat silence before a vehicle is reported silent
    signing_key: bytes | None = None  # MAVLink 2 signing of everything sent (32 bytes)
    gcs_out: str | None = None  # udp:HOST:PORT: every vehicle's MAVLink mirrored to a ground station there
    gcs_control: bool = False  # what that ground station sends reaches the vehicles (else it is dropped)

    def __post_init__(self) -> None:
        if self.gcs_out is not None:
            parse_gcs_out(self.gcs_out)
        elif self.gcs_control:
            raise UavTwinError(
                "--gcs-control passes on what --gcs-out's ground station sends: give --gcs-out too"
            )
        if not 0.05 <= self.protocol_timeout_s <= 60:
            raise UavTwinError(f"--protocol-timeout: expected 0.05..60 s, got {self.protocol_timeout_s}")
        if self.upload_deadline_s is not None and not self.upload_deadline_s > 0:
            raise UavTwinError(
                f"--upload-deadline: expected a positive number of seconds, got {self.upload_deadline_s}"
            )
        if not self.answer_timeout_s > 0:
            raise UavTwinError(
                f"--timeout: expected a positive number of seconds, got {self.answer_timeout_s}"
            )
        if not self.silent_s > 0:
            raise UavTwinError(f"silent_s: expected a positive number of wall seconds, got {self.silent_s}")

    @property
    def gcs_out_address(self) -> tuple[str, int] | None:
        """Where the vehicles' MAVLink is mirrored to (``--gcs-out``), or None."""
        return None if self.gcs_out is None else parse_gcs_out(self.gcs_out)


class Unplug(NamedTuple):
    """A vehicle's link silent both ways for ``wall_s`` wall seconds from simulated ``at_s``."""

    uav: int  # 0-based vehicle index
    at_s: float  # simulated s since 00:00
    wall_s: float  # wall s


@dataclass(frozen=True)
class FaultConfig:
    """Faults of the embedded twin (vehicle indices 0-based); none by default."""

    link: LinkFaults | None = None  # on the links of ``faulty_uavs`` (None: all), both ways
    faulty_uavs: frozenset[int] | None = None
    seed: int = 0  # seed of the link faults
    vehicle: tuple[VehicleFault, ...] = ()  # applied by the twin at their times
    unplugs: tuple[Unplug, ...] = ()
    twin_scenario: Scenario | None = None  # the scenario the twin flies (e.g. with clouds); None: the plan's

    def __post_init__(self) -> None:
        if self.link is not None and not self.link.active:
            _set(self, "link", None)
        if self.faulty_uavs is not None:
            _set(self, "faulty_uavs", frozenset(self.faulty_uavs))
        _set(self, "vehicle", tuple(self.vehicle))
        _set(self, "unplugs", tuple(Unplug(int(u), float(a), float(w)) for u, a, w in self.unplugs))
        for u in self.unplugs:
            if u.uav < 0 or not 0 < u.wall_s <= 3600:
                raise UavTwinError(f"--unplug {u.uav}: expected a vehicle index >= 0 and 0 < SECONDS <= 3600")

    @property
    def active(self) -> bool:
        """Does the twin get any fault?"""
        return bool(self.link is not None or self.vehicle or self.unplugs or self.twin_scenario is not None)

    def check_fleet(self, n: int) -> None:
        """Every vehicle index names one of the fleet's ``n`` vehicles; one line if not."""
        for what, idx in (
            ("--faulty-uavs", self.faulty_uavs or frozenset()),
            ("--fault", {f.uav for f in self.vehicle}),
            ("--unplug", {u.uav for u in self.unplugs}),
        ):
            bad = sorted(i for i in idx if not 0 <= i < n)
            if bad:
                raise UavTwinError(f"{what}: vehicle index {bad[0]} out of range 0..{n - 1} (0-based)")


@dataclass(frozen=True)
class SitlConfig:
    """Real autopilots: one SITL vehicle per UAV (``autopilot``), and how long they may take to be ready."""

    autopilot: str | None = None  # "ardupilot" | "px4"; None: the embedded twin (or --connect)
    dir: str | None = None  # where the SITL build is (None: UAV_TWIN_SITL_DIR; missions.sitl_builds)
    bin: str | None = None  # a bare arducopter / px4 binary instead of ``dir``
    params: str | None = None  # ArduPilot's defaults file (copter.parm) for ``bin``
    speed: float | None = None  # SITL speed-up (None: missions.window.sitl_speed)
    nice: int = 0  # the autopilots' niceness (negative: ahead of the host's other work; needs root)
    bringup_wall_s: float = BRINGUP_WALL_S  # wall s a window's lead allows the bring-up
    ready_timeout_s: float = 180.0  # wall s for every vehicle to be ready to fly (EKF, GPS, home)

    def __post_init__(self) -> None:
        if self.autopilot is not None:
            _choice("--sitl", self.autopilot, SITL_AUTOPILOTS)
        elif self.dir or self.bin or self.params:
            raise UavTwinError(
                "--sitl-dir / --sitl-bin / --sitl-params name a SITL build: give --sitl ardupilot|px4 too"
            )
        check_bringup_wall(self.bringup_wall_s)
        if self.speed is not None and not 0 < self.speed <= 1000:
            raise UavTwinError(f"--sitl-speed: expected a speed-up in (0, 1000], got {self.speed:g}")
        if not -20 <= self.nice <= 19:
            raise UavTwinError(f"--sitl-nice: expected a niceness in -20..19, got {self.nice}")
        if not self.ready_timeout_s > 0:
            raise UavTwinError(
                f"ready_timeout_s: expected a positive number of seconds, got {self.ready_timeout_s}"
            )


def check_bringup_wall(value: float) -> None:
    """One line when ``--bringup-wall`` is not a positive number of seconds (at most an hour)."""
    if not 0.0 < value <= 3600.0:
        raise UavTwinError(f"--bringup-wall: expected wall seconds in (0, 3600], got {value:g}")


@dataclass(frozen=True)
class TwinConfig:
    """The embedded twin: its processes, the autopilot it behaves as, its pacing at speed max."""

    process: bool = True  # in its own process (its own GIL: it runs beside the executor); else a thread
    shards: int = 1  # in this many processes, each flying a share of the fleet
    autopilot: str = "px4"  # the autopilot it claims and behaves as: "px4" | "ardupilot"
    timing: str = "ideal"  # its moves: "ideal" (distance / speed) | "autopilot" (plus measured delays)
    max_lead_s: float = 120.0  # speed max: how far (sim s) it may run ahead of what was logged

    def __post_init__(self) -> None:
        if not 1 <= self.shards <= MAX_SHARDS:
            raise UavTwinError(f"--twin-shards: expected 1 to {MAX_SHARDS} processes, got {self.shards}")
        _choice("--twin-autopilot", self.autopilot, TWIN_AUTOPILOTS)
        _choice("--twin-timing", self.timing, TWIN_TIMINGS)
        if not self.max_lead_s > 0:
            raise UavTwinError(
                f"max_lead_s: expected a positive number of simulated seconds, got {self.max_lead_s}"
            )


@dataclass(frozen=True)
class OutputConfig:
    """What the run writes and prints beside the flight: the log's pace, the progress bar, the summary."""

    flush_every_s: float = 1.0  # wall s between MCAP chunk flushes
    location_every_s: float = 30.0  # sim s between LocationFix / FrameTransform per UAV
    scene_every_s: float = 30.0  # sim s between SceneUpdates
    progress: bool = True  # a progress bar on a terminal
    print_summary: bool = True
    quiet: bool = False  # print nothing but errors
    end_grace_s: float = 2.0  # wall s to wait for the end-of-day samples

    def __post_init__(self) -> None:
        for name in ("flush_every_s", "location_every_s", "scene_every_s"):
            if not getattr(self, name) > 0:
                raise UavTwinError(
                    f"{name}: expected a positive number of seconds, got {getattr(self, name)}"
                )
        if not self.end_grace_s >= 0:
            raise UavTwinError(f"end_grace_s: expected wall seconds >= 0, got {self.end_grace_s}")


#: what a run prints when nobody watches it (benches, sweeps, tests)
HEADLESS = OutputConfig(progress=False, print_summary=False, quiet=True)


@dataclass(frozen=True)
class RunConfig:
    """Everything ``uav-twin run`` is asked to do, checked when built.

    The vehicles: the embedded twin (default), one SITL vehicle per UAV (``sitl.autopilot``), or those
    ``connect`` names (one UDP listen URL per UAV); ``attach``: they already fly this plan.  The flown
    window: from ``first_hour``:00 (from the plan's state then) to ``end_s`` (simulated s since 00:00;
    None: the end of the plan)."""

    speed: float | None = 720.0  # simulated s per wall s; None: as fast as possible
    base_port: int = 14540  # embedded twin: vehicle i talks to base_port + i, passing over 14550
    connect: tuple[str, ...] | None = None  # vehicles that already run, one URL per UAV
    attach: bool = False  # the vehicles already fly this plan: no upload where they hold it
    on_stop: str = "land"  # a stop request during the day: "land" or "hold" every UAV
    first_hour: int = 0
    end_s: float | None = None
    link: LinkConfig = field(default_factory=LinkConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    sitl: SitlConfig = field(default_factory=SitlConfig)
    twin: TwinConfig = field(default_factory=TwinConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    # the energy model the flight is judged by (its airframe; None: the plan's scenario's): every
    # vehicle gets the energy shadow on it
    energy_model: Scenario | None = None
    # the deviation watch warns once per UAV when the vehicle's measured consumption parts from the
    # model's over the window by more than this share of the model's
    energy_tol_frac: float = ENERGY_TOL_FRAC

    def __post_init__(self) -> None:
        if not 0.0 < self.energy_tol_frac <= 10.0:
            raise UavTwinError(
                f"--energy-tol: expected a share in (0, 10] (0.1 = 10 %), got {self.energy_tol_frac}"
            )
        if self.speed is not None and not self.speed > 0:
            raise UavTwinError(f"--speed: expected a positive number or 'max', got {self.speed!r}")
        if not 1 <= self.base_port <= 65535 - 300:
            raise UavTwinError(f"--base-port: expected a UDP port 1..65235, got {self.base_port}")
        if self.connect is not None:
            _set(self, "connect", tuple(self.connect) or None)
        _choice("--on-stop", self.on_stop, ON_STOP)
        if self.sitl.autopilot and (self.connect or self.attach):
            raise UavTwinError("--sitl starts its own vehicles: leave out --connect and --attach")
        if self.connect and self.faults.active:
            raise UavTwinError(
                "--loss/--delay/--fault/--unplug/--cloud act on the embedded twin: without --connect "
                "(or start `uav-twin twin` with them and --connect to it)"
            )

    @classmethod
    def headless(cls, base_port: int = 14540, *, speed: float | None = None, **fields: object) -> RunConfig:
        """A run nobody watches (benches, sweeps, tests): as fast as possible unless ``speed`` says,
        printing nothing; ``fields``: any other of :class:`RunConfig`'s."""
        fields.setdefault("output", HEADLESS)
        return cls(speed=speed, base_port=base_port, **fields)  # type: ignore[arg-type]

    @property
    def avoid_ports(self) -> frozenset[int]:
        """The ports the run's vehicle ports pass over: the ground stations' 14550 and ``--gcs-out``'s."""
        gcs = self.link.gcs_out_address
        return frozenset({GCS_PORT} if gcs is None else {GCS_PORT, gcs[1]})

    @property
    def starts_twin(self) -> bool:
        """Does the run start the embedded twin (no SITL, no vehicles given)?"""
        return not self.connect and not self.attach and not self.sitl.autopilot

    def check_plan(self, plan: Plan) -> None:
        """What needs the plan's fleet: one vehicle per UAV, fault indices in the fleet; one line if not."""
        if self.connect and len(self.connect) != plan.n_uavs:
            raise UavTwinError(
                f"the plan's fleet has {plan.n_uavs} UAVs but {len(self.connect)} vehicles were given "
                "(--connect)"
            )
        self.faults.check_fleet(plan.n_uavs)


class StopRequest:
    """Ends a run's day early and cleanly: :meth:`set` it (from a signal handler, another thread) with
    the reason (e.g. ``"SIGTERM"``); the run then lands or holds every UAV (``RunConfig.on_stop``)."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.reason = ""

    def set(self, reason: str = "stop") -> None:
        self.reason = reason
        self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()
