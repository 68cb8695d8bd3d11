"""Real autopilots as the executor's vehicles: one SITL process per UAV (ArduCopter or PX4 SIH).

:func:`find_build` (:mod:`missions.sitl_builds`) locates a build: an ArduPilot or PX4-Autopilot
checkout as their build tools leave it, a bare binary, or a folder of ``run.sh`` wrappers, named by
``--sitl-dir`` / ``--sitl-bin``, else by ``UAV_TWIN_SITL_DIR``; :class:`SitlFleet` starts one vehicle per
UAV at that UAV's home, each with its own system id, ports and working folder, and stops them all again.
The children die with the executor however it ends: a clean exit or an exception stops them (SIGTERM,
then SIGKILL), and the kernel kills them if the executor itself is killed (``PR_SET_PDEATHSIG``), so no
SITL process is ever left behind.

Ports.  ArduCopter SITL sends its MAVLink to ``127.0.0.1:PORT`` (``--serial0 udpclient:127.0.0.1:PORT``)
and binds TCP 5760 + 10 * INSTANCE (and the next ports) for its other serial ports.  PX4 instance k
binds its API link on UDP 14580 + k (and 18570 + k, 14280 + k, 13030 + k, 19450 + k for its other
links) and sends to 14540 + k, but to 14549 for every k > 9; so the ground station listens on a
port of its own and writes to 14580 + k first, and PX4 answers to whoever wrote (its MAVLink UDP
link adopts the first peer).  Every port is probed free before a vehicle starts.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uav_twin.missions.ports import port_free
from uav_twin.missions.sitl_builds import (  # noqa: F401 (the SITL builds, as callers know them here)
    AUTOPILOTS,
    SITL_ENV,
    SitlBuild,
    SitlError,
    find_build,
    launch,
)
from uav_twin.missions.vehicles import OwnTime
from uav_twin.twin.emulator.ports import GCS_PORT

_HOW = "point --sitl-dir or --sitl-bin at the autopilot's build (see docs/autopilots.md)"


def _udp_free(port: int) -> bool:
    return port_free(port, socket.SOCK_DGRAM)


def _tcp_free(port: int) -> bool:
    return port_free(port, socket.SOCK_STREAM)


def _child_setup(nice: int) -> None:  # pragma: no cover - runs in the child between fork and exec
    """The child gets SIGKILL when the executor dies, however it dies (Linux prctl), and the
    niceness ``nice`` where the host allows it."""
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    os.setpgrp()  # its own process group: a Ctrl-C at the terminal goes to the executor alone
    if nice:
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, 0, nice)


@dataclass(frozen=True)
class Vehicle:
    """One started SITL vehicle: where its MAVLink arrives, its system id and instance."""

    index: int
    port: int  # the UDP port the ground station listens on
    sysid: int
    instance: int
    remote: tuple[str, int] | None = None  # where the ground station writes first (PX4), else None


def _px4_bin_dir(build: SitlBuild, work: Path) -> Path | None:
    """PX4's shell scripts call ``px4-<command>`` clients, links to the ``px4`` binary.  A build
    copied without links holds small text files there instead: make real links in ``work``."""
    bins = sorted(p for p in build.bin_dir.glob("px4-*") if p.name != "px4-alias.sh")
    if not bins or all(os.access(p, os.X_OK) for p in bins):
        return None
    out = work / "px4-bin"
    out.mkdir(exist_ok=True)
    for p in bins:
        link = out / p.name
        if not link.exists():
            link.symlink_to(build.bin_dir / "px4")
    return out


@dataclass
class SitlFleet(OwnTime):
    """One SITL vehicle per UAV.  ``homes``: (lat, lon, alt AMSL m) per UAV; ``speedup``: simulated
    seconds per wall second asked of the autopilot; ``start_unix`` (ArduCopter): the vehicle's UTC at
    boot; ``params``: PX4 parameters set at boot (``PX4_PARAM_<NAME>``), e.g. for logging;
    ``nice``: the autopilots' niceness (negative: ahead of the host's other work, where the host
    allows it, e.g. as root; a starved PX4 SIH runs its controllers late on its own clock)."""

    build: SitlBuild
    homes: list[tuple[float, float, float]]
    speedup: float = 10.0
    start_unix: float | None = None
    base_port: int = 14540
    params: dict[str, float] = field(default_factory=dict)
    nice: int = 0
    avoid: frozenset[int] = frozenset({GCS_PORT})  # ports the ground station listens on none of
    vehicles: list[Vehicle] = field(default_factory=list)
    _procs: list[subprocess.Popen] = field(default_factory=list)
    _logs: list[Path] = field(default_factory=list)
    _work: Path | None = None

    def __enter__(self) -> SitlFleet:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def endpoints(self) -> list[tuple[str, int]]:
        """(host, port) the ground station listens on, per UAV."""
        return [("127.0.0.1", v.port) for v in self.vehicles]

    def start(self) -> None:
        if not os.access(self.build.program, os.X_OK):
            raise SitlError(f"{self.build.program}: not executable ({_HOW})")
        self._work = Path(tempfile.mkdtemp(prefix=f"uav-twin-{self.build.autopilot}-"))
        try:
            ports: set[int] = set()
            instances: set[int] = set()
            for i, home in enumerate(self.homes):
                v = self._pick(i, ports, instances)
                self.vehicles.append(v)
                self._spawn(v, home)
        except BaseException:
            self.stop()
            raise

    def _pick(self, i: int, taken: set[int], instances: set[int]) -> Vehicle:
        """A free listen port and a free autopilot instance for UAV ``i``.  PX4 instances 0-9 send to
        14540 + k, where the ground station then listens (a plain ``--connect`` reaches them); later ones
        need the ground station to write first."""
        for k in range(200):
            if k in instances:
                continue
            if self.build.autopilot == "px4":
                bound = (14580, 18570, 14280, 13030, 19450)
                if not all(_udp_free(b + k) for b in bound):
                    continue
                if k <= 9:
                    port = 14540 + k
                    if port in taken or port in self.avoid or not _udp_free(port):
                        continue
                    taken.add(port)
                else:
                    port = self._free_port(taken)  # taken by it
                instances.add(k)
                return Vehicle(i, port, k + 1, k, remote=("127.0.0.1", 14580 + k))  # MAV_SYS_ID = k + 1
            if all(_tcp_free(5760 + 10 * k + d) for d in (0, 2, 3)):
                instances.add(k)
                return Vehicle(i, self._free_port(taken), i + 1, k)
        raise SitlError(f"no free ports for a {self.build.autopilot} SITL instance for uav{i}")

    def _free_port(self, taken: set[int]) -> int:
        port = self.base_port
        while port in taken or port in self.avoid or not _udp_free(port):
            port += 1
        taken.add(port)
        return port

    def _spawn(self, v: Vehicle, home: tuple[float, float, float]) -> None:
        assert self._work is not None
        work = self._work / f"uav{v.index}"
        work.mkdir()
        start = launch(
            self.build,
            port=v.port,
            instance=v.instance,
            sysid=v.sysid,
            home=home,
            speedup=self.speedup,
            start_unix=self.start_unix,
            work=work,
        )
        env = {**os.environ, **start.env}
        if self.build.autopilot == "px4":
            env.update({f"PX4_PARAM_{k}": f"{val:g}" for k, val in self.params.items()})
            bins = _px4_bin_dir(self.build, self._work)
            if bins is not None:
                env["PATH"] = f"{bins}{os.pathsep}{env.get('PATH', '')}"
        log = work / "console.log"
        self._logs.append(log)
        with open(log, "wb") as out:
            try:
                p = subprocess.Popen(
                    start.argv,
                    cwd=work,
                    env=env,
                    stdin=subprocess.DEVNULL,
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    preexec_fn=functools.partial(_child_setup, self.nice),
                )
            except OSError as err:
                raise SitlError(f"{self.build.program}: cannot start ({err.strerror}; {_HOW})") from None
        self._procs.append(p)

    def dead(self) -> list[str]:
        """One line per vehicle whose process has ended: its exit status and the last console line."""
        out = []
        for v, p, log in zip(self.vehicles, self._procs, self._logs, strict=False):
            if p.poll() is not None:
                tail = ""
                with contextlib.suppress(OSError):
                    lines = [s for s in log.read_text(errors="replace").splitlines() if s.strip()]
                    tail = lines[-1][-160:] if lines else ""
                out.append(f"uav{v.index}: the {self.build.autopilot} SITL exited ({p.returncode}): {tail}")
        return out

    def record(self, received: int) -> dict[str, Any]:
        """The run's :class:`missions.vehicles.Vehicles` record: the speed-up asked of the autopilots."""
        return {"sitl_speedup": self.speedup}

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self._procs]

    def stop(self, timeout_s: float = 10.0) -> None:
        """SIGTERM every vehicle, SIGKILL what is still there after ``timeout_s``; remove the work
        folders."""
        for p in self._procs:
            if p.poll() is None:
                with contextlib.suppress(OSError):
                    p.send_signal(signal.SIGTERM)
        end = time.monotonic() + timeout_s
        for p in self._procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(max(0.1, end - time.monotonic()))
            if p.poll() is None:
                with contextlib.suppress(OSError):
                    p.kill()
                p.wait()
        self._procs.clear()
        if self._work is not None:
            shutil.rmtree(self._work, ignore_errors=True)
            self._work = None


def sitl_fleet(
    plan: Any,
    autopilot: str,
    sitl_dir: str | None,
    speed: float | None,
    start_s: float,
    base_port: int,
    *,
    sitl_bin: str | None = None,
    sitl_params: str | None = None,
    avoid: frozenset[int] = frozenset({GCS_PORT}),
    nice: int = 0,
) -> Any:
    """A :class:`missions.sitl.SitlFleet` for ``plan`` (not started): one vehicle per UAV at its home,
    ArduCopter's UTC at the window's start ``start_s`` of the plan's day; the build as
    :func:`find_build` finds it from ``sitl_dir`` / ``sitl_bin`` / ``sitl_params``; ``nice``: the
    autopilots' niceness (:class:`SitlFleet`)."""
    from uav_twin.missions.items import enu_to_latlon_e7, home_xy
    from uav_twin.missions.summary import day_epoch_ns
    from uav_twin.missions.window import sitl_speed

    build = find_build(autopilot, sitl_dir, sitl_bin=sitl_bin, sitl_params=sitl_params)
    homes = []
    for i in range(plan.n_uavs):
        lat, lon = enu_to_latlon_e7(*home_xy(plan.scenario, i), plan.origin)
        homes.append((lat / 1e7, lon / 1e7, plan.origin[2]))
    start_unix = day_epoch_ns(plan) / 1e9 + start_s
    speedup = speed or sitl_speed(autopilot, plan.n_uavs)
    return SitlFleet(build, homes, speedup, start_unix, base_port, nice=nice, avoid=avoid)
