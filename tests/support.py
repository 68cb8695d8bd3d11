"""Small helpers for tests and benchmarks that drive the twin with real sockets.

* :func:`free_base_port` - a base port where both the client ports (base + i) and the
  vehicles' own ports (base + 1000 + i) are free right now, inside a given range.
* :func:`schedule_mission` - an hourly level schedule (0 ground, 1 serve, 2 charge) as
  MISSION_ITEM_INT tuples in PX4's mission format (a wait to each hour that changes, the mission
  going on after a landing); :data:`DAY_PARAMS` - what such a day needs set on PX4.
* :class:`Gcs` - a minimal pymavlink ground station on one UDP port (``udpin`` style).
* :func:`paused_fleet` - a started, paused in-process fleet with a :class:`Gcs` that heard it.
* :func:`run_argv`, :func:`twin_argv`, :func:`udpin_urls` - command lines for ``uav-twin run`` /
  ``uav-twin twin`` in a child process, and the ``--connect`` URLs of a fleet's ports.
* :func:`wait_for_size`, :func:`sigkill` - wait for a child's log to grow; kill a child hard.
* :func:`synthetic_mapping`, :data:`PAPER_MIN_SERVING` - a concave mapping meeting a minimum
  serving profile, and the authors' profile.
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from uav_twin.missions.ports import free_base_port, port_free  # noqa: F401 (helpers of the tests)
from uav_twin.policies.common.synthetic import DEFAULT_MIN_SERVING
from uav_twin.twin.emulator.fleet import FleetEmulator
from uav_twin.twin.emulator.personality import PX4
from uav_twin.twin.model import physics
from uav_twin.twin.model.mapping import ServiceMap
from uav_twin.twin.model.scenario import Scenario

M = mavlink


#: The UDP ranges ports are drawn from: the tests', and the benchmarks'.
TEST_PORTS = (20000, 39999)
BENCH_PORTS = (40000, 49999)

#: Wall seconds without a HEARTBEAT after which ground stations call a link lost (MAVSDK's
#: default; QGroundControl's is longer): the twin's heartbeats must never leave such a gap. The
#: twin beats at 1-2 Hz, so this holds on a loaded machine too.
LINK_LOST_S = 3.0


#: PX4 (the twin's default personality) after a mission that ends on the ground: touchdown -> disarmed,
#: s: the land detector, then COM_DISARM_LAND (2 s by default)
PX4_DISARM_AFTER_TOUCHDOWN_S = PX4.timing.land_complete_s + 2.0

#: What a day of :func:`schedule_mission` needs on PX4: no preflight auto-disarm while the vehicle
#: waits on the ground for its first take-off.
DAY_PARAMS = {"COM_DISARM_PRFLT": -1.0}


def schedule_mission(s: Scenario, schedule: Sequence[int], start_level: int = 0) -> list[tuple]:
    """Mission items for an hourly schedule of levels, started at 00:00, as PX4 flies them: a
    NAV_DELAY (seconds, frame MISSION) waits on the ground and a NAV_LOITER_TIME here in the air up
    to each hour that changes; the first take-off is a NAV_TAKEOFF and a take-off after a landing a
    NAV_WAYPOINT (PX4 takes one NAV_TAKEOFF per mission).  Each tuple is
    (command, frame, p1, p2, p3, p4, x, y, z) for MISSION_ITEM_INT (x = y = 0: "here")."""
    heights = [h - s.levels.ground for h in s.heights]
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items: list[tuple] = []
    prev = start_level
    t = 0.0  # when the previous item is done, simulated s
    took_off = False
    for hour, a in enumerate(schedule):
        if a == prev:
            continue
        wait = hour * 3600.0 - t
        if prev == 0:
            items.append((M.MAV_CMD_NAV_DELAY, M.MAV_FRAME_MISSION, wait, -1, -1, -1, 0, 0, 0.0))
        else:
            items.append((M.MAV_CMD_NAV_LOITER_TIME, rel, wait, 0, 0, 0, 0, 0, heights[prev]))
        if a == 0:
            items.append((M.MAV_CMD_NAV_LAND, rel, 0, 0, 0, 0, 0, 0, 0.0))
        else:
            cmd = M.MAV_CMD_NAV_TAKEOFF if prev == 0 and not took_off else M.MAV_CMD_NAV_WAYPOINT
            took_off = took_off or prev == 0
            items.append((cmd, rel, 0, 0, 0, 0, 0, 0, heights[a]))
        t = hour * 3600.0 + float(physics.transit_time(s, prev, a))
        prev = a
    return items


class Gcs:
    """A pymavlink ground station listening on 127.0.0.1:``port`` (sysid 255, compid 190)."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190, target: int = 1):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.addr: tuple[str, int] | None = None
        self.target = target
        self.queue: list[Any] = []
        self.rx_frames = 0  # frames parsed so far (also those no caller asked for)

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> Gcs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(self, msg: Any) -> None:
        assert self.addr is not None, "no vehicle heard yet"
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def send_raw(self, data: bytes) -> None:
        assert self.addr is not None
        self.sock.sendto(data, self.addr)

    def poll(self) -> list[Any]:
        """Read what is waiting (at most ~50 ms); returns the parsed messages."""
        out: list[Any] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                break
            self.addr = addr
            msgs = self.mav.parse_buffer(data) or []
            self.rx_frames += len(msgs)
            out.extend(m for m in msgs if m.get_type() != "BAD_DATA")
            self.sock.settimeout(0.0)
        self.sock.settimeout(0.05)
        return out

    def recv(self, pred: Callable[[Any], bool], timeout: float = 5.0) -> Any:
        """The first message (queued or new) for which ``pred`` is true; TimeoutError otherwise."""
        deadline = time.monotonic() + timeout
        while True:
            for i, m in enumerate(self.queue):
                if pred(m):
                    del self.queue[i]
                    return m
            self.queue.clear()
            if time.monotonic() > deadline:
                raise TimeoutError("no matching message")
            self.queue = self.poll()

    def recv_type(self, mtype: str, timeout: float = 5.0, **match: Any) -> Any:
        def pred(m: Any) -> bool:
            return m.get_type() == mtype and all(getattr(m, k) == v for k, v in match.items())

        return self.recv(pred, timeout)

    def wait_heartbeat(self, timeout: float = 5.0) -> Any:
        return self.recv_type("HEARTBEAT", timeout)

    def command(self, cmd: int, *params: float, timeout: float = 2.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(M.MAVLink_command_long_message(self.target, 1, cmd, 0, *p))
        return self.recv_type("COMMAND_ACK", timeout, command=cmd).result

    def set_param(self, name: str, value: float, timeout: float = 2.0) -> float:
        """PARAM_SET ``name`` = ``value`` (REAL32); returns the value the echo carries."""
        self.send(M.MAVLink_param_set_message(self.target, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32))
        return self.recv_type("PARAM_VALUE", timeout, param_id=name).param_value

    def upload(self, items: Sequence[tuple], timeout: float = 5.0) -> int:
        """Upload (command, frame, p1..p4, x, y, z) tuples; returns the MISSION_ACK type."""
        self.send(M.MAVLink_mission_count_message(self.target, 1, len(items), 0))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.recv(
                lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), timeout
            )
            if m.get_type() == "MISSION_ACK":
                return m.type
            cmd, frame, p1, p2, p3, p4, x, y, z = items[m.seq]
            self.send(
                M.MAVLink_mission_item_int_message(
                    self.target, 1, m.seq, frame, cmd, 0, 1, p1, p2, p3, p4, x, y, z, 0
                )
            )
        raise TimeoutError("mission upload")


@contextmanager
def paused_fleet(
    base_port: int, n_uavs: int = 1, scenario: Scenario | None = None, params: dict | None = None
) -> Iterator[tuple[FleetEmulator, Gcs]]:
    """A started :class:`FleetEmulator` (``speed=None``, paused; ``params`` default
    :data:`DAY_PARAMS`) on ``base_port`` and a :class:`Gcs` on ``base_port`` that has heard vehicle
    1's heartbeat (3 s at most); both closed on exit."""
    fleet = FleetEmulator(
        scenario if scenario is not None else Scenario(),
        n_uavs=n_uavs,
        base_port=base_port,
        speed=None,
        start_paused=True,
        params=DAY_PARAMS if params is None else params,
    )
    fleet.start()
    try:
        with Gcs(base_port) as gcs:
            gcs.wait_heartbeat(3.0)
            yield fleet, gcs
    finally:
        fleet.stop()


# ----------------------------------------------------------------------------- child processes
MAX_UAVS = 200  # the ports a test's run draws are free for a fleet this large


def _child_main(send: Any, fn: Callable[..., Any], args: tuple) -> None:
    import asyncio
    import traceback

    sent = []

    def deliver(value: Any) -> None:
        send.send(("ok", value))
        sent.append(True)

    try:
        asyncio.run(fn(deliver, *args))
    except BaseException:  # every failure goes back to the test
        if not sent:
            send.send(("error", traceback.format_exc()))
        raise
    if not sent:
        send.send(("error", f"{fn.__name__} returned without delivering a result"))


def answer_from_child(fn: Callable[..., Any], *args: Any, timeout: float) -> tuple[Any, int | None]:
    """Run ``asyncio.run(fn(deliver, *args))`` in a spawned process and return (what it passed to
    ``deliver``, the child's exit code).  A client library whose native teardown can abort the
    process (MAVSDK's ``mavsdk_destroy``) runs there: ``fn`` delivers its result before it tears
    the client down, so an abort after that costs the test nothing.  An exception in the child
    before it delivered fails the test with the child's traceback."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child_main, args=(send, fn, args), daemon=True)
    proc.start()
    send.close()
    try:
        if not recv.poll(timeout):
            raise AssertionError(f"{fn.__name__}: no answer from the child process in {timeout:.0f} s")
        try:
            kind, value = recv.recv()
        except EOFError:
            raise AssertionError(f"{fn.__name__}: the child process ended without an answer") from None
    finally:
        proc.join(10.0)
        if proc.is_alive():
            proc.kill()
            proc.join(5.0)
    if kind == "error":
        raise AssertionError(f"{fn.__name__} failed in the child process:\n{value}")
    return value, proc.exitcode


def uav_twin_argv(command: str, *args: str) -> list[str]:
    """``python -m uav_twin COMMAND ARGS...`` with this interpreter."""
    return [sys.executable, "-m", "uav_twin", command, *args]


def run_replay_cli(log: str | Path, out: str | Path, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """``uav-twin replay LOG --out OUT --no-plots`` as a child process, output captured as text."""
    argv = uav_twin_argv("replay", str(log), "--out", str(out), "--no-plots")
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout)


def run_argv(plan: str | Path, out: str | Path, *flags: str) -> list[str]:
    """``uav-twin run --plan PLAN --out OUT --no-progress FLAGS...`` (see :func:`uav_twin_argv`); an
    embedded twin's run gets ports drawn at random (:func:`free_base_port`) unless FLAGS name them."""
    own = {"--base-port", "--connect", "--sitl"}.intersection(flags)
    ports = () if own else ("--base-port", str(free_base_port(MAX_UAVS)))
    return uav_twin_argv("run", "--plan", str(plan), "--out", str(out), "--no-progress", *ports, *flags)


def twin_argv(n_uavs: int, base_port: int, scenario: str | Path, *flags: str) -> list[str]:
    """``uav-twin twin --uavs N --base-port BASE --scenario SCENARIO FLAGS...``."""
    return uav_twin_argv(
        "twin", "--uavs", str(n_uavs), "--base-port", str(base_port), "--scenario", str(scenario), *flags
    )


def udpin_urls(base_port: int, n: int) -> list[str]:
    """The ``--connect`` URLs of ``n`` vehicles' client ports ``base_port + i`` on loopback."""
    return [f"udpin://127.0.0.1:{base_port + i}" for i in range(n)]


def wait_for_size(path: Path, size: int, timeout: float, poll_s: float = 0.1) -> bool:
    """Wait (at most ``timeout`` s of wall time) until ``path`` exists and is larger than ``size``
    bytes, e.g. a child's log that grows past its header; returns whether it did."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size > size:
            return True
        time.sleep(poll_s)
    return False


def sigkill(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGKILL a child process (no clean-up of its own) and reap it; returns its exit status."""
    os.kill(proc.pid, signal.SIGKILL)
    return proc.wait(timeout)


#: PX4 SIH's niceness in the tests: ahead of whatever else keeps the host busy (as root, as CI runs;
#: elsewhere the host refuses it and it runs at its own).  Measured beside two CPU-bound loops: PX4
#: SIH at factor 10 and niceness 0 runs its controllers and land detector late on its own clock (a
#: 5 m landing detected after 8.5-18.2 simulated s against 8.2-8.8 on an idle host); at -19, 8.7-9.7 s.
SITL_NICE = -19


def sitl_nice(autopilot: str) -> int:
    """The niceness to run ``autopilot``'s SITL build at in the tests: :data:`SITL_NICE` for PX4 SIH,
    0 for ArduCopter, whose SITL steps physics and controllers together: a busy host slows its clock
    as a whole, with the ground station's; ahead of the host it would outrun the ground station."""
    return SITL_NICE if autopilot == "px4" else 0


#: MAVProxy's launcher: beside this Python, else on PATH (None: not installed)
MAVPROXY = shutil.which(
    "mavproxy.py", path=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"
)


def start_mavproxy(master: str, cwd: Path, *flags: str) -> subprocess.Popen:
    """Headless MAVProxy (``mavproxy.py`` beside this Python) with its ``--master``: commands go to its
    stdin, its console comes back line by line on its stdout.  It runs in a session of its own, so
    :func:`stop_mavproxy` ends the processes it forks too."""
    return subprocess.Popen(
        [MAVPROXY, "--master", master, *flags],  # type: ignore[list-item]
        cwd=cwd,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},  # its print() output would wait in a pipe buffer
        start_new_session=True,
    )


def stop_mavproxy(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    """SIGKILL MAVProxy and every process it forked (nothing of theirs to keep; MAVProxy sits out
    SIGTERM), and reap it; a forked child left alive would hold its UDP port."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout)


def sigkill_when_grown(
    argv: Sequence[str], log: Path, size: int, timeout: float, after_s: float = 0.0, **popen: Any
) -> bool:
    """Start ``argv`` as a child (``popen``: keyword arguments for :class:`subprocess.Popen`), wait
    until its ``log`` is larger than ``size`` bytes (:func:`wait_for_size`) and ``after_s`` s more,
    then :func:`sigkill` it (also when the log did not grow); returns whether the log grew."""
    proc = subprocess.Popen(argv, **popen)
    try:
        grew = wait_for_size(log, size, timeout)
        if grew:
            time.sleep(after_s)
        return grew
    finally:
        sigkill(proc)


# ----------------------------------------------------------------------------- hostile input
_FIELD_RANGES = {
    "int8_t": (-128, 127),
    "uint8_t": (0, 255),
    "int16_t": (-32768, 32767),
    "uint16_t": (0, 65535),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
    "uint8_t_mavlink_version": (0, 255),
}
_FLOATS = (0.0, -0.0, 1.0, -1.0, 1e38, -1e38, float("nan"), float("inf"), float("-inf"), 1e-45)


def _random_value(rng: random.Random, ftype: str, length: int) -> Any:
    if ftype == "char":
        return bytes(rng.randrange(256) for _ in range(max(1, length)))
    if length:
        return [_random_value(rng, ftype, 0) for _ in range(length)]
    if ftype in ("float", "double"):
        return rng.choice(_FLOATS) if rng.random() < 0.4 else rng.uniform(-1e6, 1e6)
    lo, hi = _FIELD_RANGES.get(ftype, (0, 255))
    return rng.choice((lo, hi, 0, 1)) if rng.random() < 0.3 else rng.randint(lo, hi)


def random_message(rng: random.Random, target: int | None = None) -> Any:
    """A pymavlink message of a random type from the common dialect with random field values;
    ``target`` (if the message has target_system) is put there half of the time."""
    cls = rng.choice(list(M.mavlink_map.values()))
    args = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        idx = cls.ordered_fieldnames.index(name)
        length = cls.array_lengths[idx]
        if name == "target_system" and target is not None and rng.random() < 0.5:
            args.append(target)
        elif name == "target_component" and target is not None and rng.random() < 0.5:
            args.append(rng.choice((0, 1)))
        else:
            args.append(_random_value(rng, ftype, length))
    return cls(*args)


def hostile_datagrams(rng: random.Random, sysid: int, n: int, mav: Any | None = None) -> list[bytes]:
    """``n`` datagrams of hostile input for the vehicle ``sysid``: random bytes, runs of MAVLink
    magic, truncated frames, frames with a bad CRC, valid frames of random types with random
    fields (commands and mission items included), and valid commands for other targets."""
    mav = mav if mav is not None else M.MAVLink(None, srcSystem=rng.randint(1, 255), srcComponent=190)
    out: list[bytes] = []
    for _ in range(n):
        kind = rng.randrange(8)
        if kind == 0:
            out.append(bytes(rng.randrange(256) for _ in range(rng.randint(1, 600))))
        elif kind == 1:
            out.append(bytes((rng.choice((0xFD, 0xFE)),)) * rng.randint(1, 300))
        else:
            try:
                if kind == 6:  # a well-formed command for another vehicle or component
                    other = rng.choice([s for s in (0, sysid + 1, sysid + 7, 255) if s != sysid and s != 0])
                    tcomp = 1 if rng.random() < 0.5 else rng.randint(2, 255)
                    tsys = other if tcomp == 1 else sysid
                    arm = M.MAV_CMD_COMPONENT_ARM_DISARM
                    msg = M.MAVLink_command_long_message(tsys, tcomp, arm, 0, 1, *[0] * 6)
                elif kind == 7:
                    msg = M.MAVLink_mission_item_int_message(
                        sysid, 1, rng.randint(0, 5), rng.randint(0, 20), rng.choice((16, 21, 22, 93, 999)),
                        0, 1,
                        *(_random_value(rng, "float", 0) for _ in range(4)),
                        rng.randint(-(2**31), 2**31 - 1), rng.randint(-(2**31), 2**31 - 1),
                        _random_value(rng, "float", 0), 0,
                    )  # fmt: skip
                else:
                    msg = random_message(rng, sysid)
                frame = bytearray(msg.pack(mav))
            except Exception:  # a random value pymavlink cannot pack: use raw bytes instead
                out.append(bytes(rng.randrange(256) for _ in range(40)))
                continue
            if kind == 2:  # truncated
                frame = frame[: rng.randint(1, max(1, len(frame) - 1))]
            elif kind == 3:  # bad CRC or a flipped byte
                frame[rng.randrange(len(frame))] ^= 1 << rng.randrange(8)
            elif kind == 4 and rng.random() < 0.5:  # several frames, garbage between
                frame += bytes(rng.randrange(256) for _ in range(rng.randint(0, 20))) + msg.pack(mav)
            out.append(bytes(frame))
    return out


def fuzz_fleet(
    fleet: Any, gcss: Sequence[Gcs], seconds: float, seed: int = 0, per_vehicle_hz: float = 1500.0
) -> dict[str, Any]:
    """Send :func:`hostile_datagrams` to every vehicle's port for ``seconds`` of wall time from
    each vehicle's ground station socket (so replies come back there), at about ``per_vehicle_hz``
    datagrams per second each, while timing every vehicle's heartbeats as they arrive.

    Returns ``sent`` (datagrams), ``hb_max_gap_s`` (worst gap between two heartbeats of one
    vehicle, wall s, at the client), ``heartbeats`` (per vehicle) and ``received`` (frames)."""
    rng = random.Random(seed)
    n = len(gcss)
    pools = [hostile_datagrams(rng, i + 1, 3000) for i in range(n)]
    addrs = [("127.0.0.1", fleet.local_ports[i]) for i in range(n)]
    for g in gcss:
        g.sock.settimeout(0.0)
    last: list[float | None] = [None] * n
    gap = [0.0] * n
    beats = [0] * n
    sent = received = 0
    t0 = time.monotonic()
    end = t0 + seconds
    burst = max(1, int(per_vehicle_hz * 0.005))
    k = 0
    try:
        while True:
            now = time.monotonic()
            if now >= end:
                break
            for i, g in enumerate(gcss):
                pool = pools[i]
                for _ in range(burst):
                    try:
                        g.sock.sendto(pool[k % len(pool)], addrs[i])
                        sent += 1
                    except OSError:
                        pass
                    k += 1
            for i, g in enumerate(gcss):
                while True:
                    try:
                        data, _addr = g.sock.recvfrom(65535)
                    except (BlockingIOError, TimeoutError):
                        break
                    t = time.monotonic()
                    try:
                        msgs = g.mav.parse_buffer(data) or []
                    except Exception:
                        msgs = []
                    received += len(msgs)
                    for m in msgs:
                        if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == i + 1:
                            if last[i] is not None:
                                gap[i] = max(gap[i], t - last[i])  # type: ignore[operator]
                            last[i] = t
                            beats[i] += 1
            # pace the sending (and check at most every 5 ms)
            slack = t0 + k / (per_vehicle_hz * n) - time.monotonic()
            if slack > 0:
                time.sleep(min(slack, 0.005))
    finally:
        for g in gcss:
            g.sock.settimeout(0.05)
    # a vehicle that went quiet at the end counts too
    now = time.monotonic()
    for i in range(n):
        if last[i] is not None:
            gap[i] = max(gap[i], now - last[i])  # type: ignore[operator]
    return {"sent": sent, "hb_max_gap_s": max(gap), "heartbeats": beats, "received": received}


def use_workspace_sitl() -> None:
    """With ``UAV_TWIN_SITL_DIR`` unset, name the workspace's SITL builds there (``shared/sitl`` beside
    the project, as ``.ci/run`` does), so the tests, the benchmarks and their children fly on them."""
    workspace = Path(__file__).resolve().parents[1].parent / "shared" / "sitl"
    if not os.environ.get("UAV_TWIN_SITL_DIR") and workspace.is_dir():
        os.environ["UAV_TWIN_SITL_DIR"] = str(workspace)


use_workspace_sitl()


def run_in_netns(script: str, cwd: Path, timeout: float) -> subprocess.CompletedProcess:
    """Run the Python ``script`` (written to ``cwd/in_ns.py``) in a network namespace of its own (root,
    ``unshare -n``, its loopback up): fixed ports such as 14550 are its own there."""
    (cwd / "in_ns.py").write_text(script)
    return subprocess.run(
        ["unshare", "-n", "sh", "-c", f"ip link set lo up && exec {sys.executable} in_ns.py"],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
    )


def sitl_build_or_skip(autopilot: str):
    """The SITL build of ``autopilot`` (``UAV_TWIN_SITL_DIR``, else the workspace's shared/sitl beside the
    project: :func:`use_workspace_sitl`), or skip the test with one line saying how to point at one."""
    import pytest

    from uav_twin.missions.sitl import SitlError, find_build

    try:
        return find_build(autopilot)
    except SitlError:
        pytest.skip(
            f"no {autopilot} SITL build: set UAV_TWIN_SITL_DIR to an ArduPilot / PX4-Autopilot build or a "
            "folder holding arducopter/run.sh and px4/run.sh (the workspace's shared/sitl)"
        )


def stock_tree(root: Path, autopilot: str) -> Path:
    """A checkout of ``autopilot`` laid out as its build tools leave it (an ArduPilot tree after
    ``./waf copter``, a PX4-Autopilot tree after ``make px4_sitl``), made in ``root`` of links to the
    workspace's build (skips without one); returns the checkout's folder."""
    from uav_twin.missions.sitl_builds import AP_BIN, AP_PARAMS, PX4_BUILD

    wrapper = sitl_build_or_skip(autopilot).root  # the run.sh folder: arducopter/ or px4/
    tree = root / {"ardupilot": "ardupilot", "px4": "PX4-Autopilot"}[autopilot]
    if autopilot == "ardupilot":
        for link, target in ((AP_BIN, "arducopter"), (AP_PARAMS, "copter.parm")):
            (tree / link).parent.mkdir(parents=True, exist_ok=True)
            (tree / link).symlink_to(wrapper / target)
    else:
        (tree / PX4_BUILD).mkdir(parents=True)
        for name in ("bin", "etc"):
            (tree / PX4_BUILD / name).symlink_to(wrapper / name)
    return tree


def env_without_sitl_dir() -> dict[str, str]:
    """This process's environment without ``UAV_TWIN_SITL_DIR``: a build named on the command line is
    the only one a child finds."""
    from uav_twin.missions.sitl import SITL_ENV

    return {k: v for k, v in os.environ.items() if k != SITL_ENV}


def child_pids(pid: int) -> list[int]:
    """The live child processes of ``pid`` (Linux /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    """Is process ``pid`` running (not a zombie)?"""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def log_events(path: str | Path) -> list[str]:
    """The /events lines of an MCAP log so far (a log still being written, or cut short, reads to its
    last whole chunk)."""
    import json

    from uav_twin.missions.mcaplog import LogReader

    if not Path(path).is_file():
        return []
    reader = LogReader(path)
    out = []
    for ch, _t, data in reader.records():
        if reader.channels.get(ch, ("",))[0] == "/events":
            out.append(json.loads(data).get("message", ""))
    return out


#: Minimum serving UAVs per hour that the authors' published code uses (P2 calibration target).
PAPER_MIN_SERVING = DEFAULT_MIN_SERVING


def synthetic_mapping(
    min_serving: list[int] | tuple[int, ...],
    max_uavs: int,
    users_per_uav: float = 100.0,
    p_min: float = 0.85,
) -> ServiceMap:
    """A simple concave mapping whose minimum serving UAVs per hour is ``min_serving``.

    Hour t has ``users_per_uav * k_t`` users; m UAVs serve ``total * min(1, m / k_t * p_min)``
    until k_t, then the rest saturates towards all users by ``ceil(k_t / p_min)``.  Waypoints lie
    on a circle of 300 m.
    """
    served, total, wps = [], [], []
    for k in min_serving:
        tot = users_per_uav * k
        row = []
        for m in range(max_uavs + 1):
            if k == 0:
                row.append(0.0)
            elif m < k:
                row.append(float(np.floor(tot * p_min * m / k * 0.99)))
            else:
                full = max(k / p_min, k + 1)
                frac = min(1.0, p_min + (1 - p_min) * (m - k) / (full - k))
                row.append(float(np.ceil(tot * frac)) if m > k else float(np.ceil(tot * p_min)))
        served.append(tuple(row))
        total.append(int(tot))
        wps.append(
            tuple(
                tuple(
                    (
                        300.0 * math.cos(2 * math.pi * j / max(m, 1)),
                        300.0 * math.sin(2 * math.pi * j / max(m, 1)),
                    )
                    for j in range(m)
                )
                for m in range(max_uavs + 1)
            )
        )
    return ServiceMap(tuple(total), tuple(served), tuple(wps), {"method": "synthetic"})
