"""Hand flight with MAVProxy's own commands against ``uav-twin twin`` as ArduPilot and as PX4 and
against the SITL builds (ArduCopter, PX4 SIH): ArduPilot ``mode guided``, ``arm throttle``, ``takeoff 20``,
``mode rtl``; PX4 ``arm throttle``, ``takeoff H`` (which PX4 does not fly: MAVProxy sends lat / lon 0, 0),
then ``long NAV_TAKEOFF ... H`` and ``long NAV_RETURN_TO_LAUNCH``.  Where each vehicle went (its modes,
the height it climbed to above home, back home, landed and disarmed) is asserted to be what the real
autopilot did (:data:`REAL`).

MAVProxy (headless, its commands on stdin) is the vehicle's only ground station; it forwards what the
vehicle sends to a side pymavlink listener (``--out``), which only listens: every wait is paced by the
vehicle's own clock (GLOBAL_POSITION_INT's ``time_boot_ms``), the wall-clock guard computed from the
speed measured on that clock.
"""

from __future__ import annotations

import contextlib
import math
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from pymavlink import mavutil

from support import (
    MAVPROXY,
    free_base_port,
    sitl_build_or_skip,
    sitl_nice,
    start_mavproxy,
    stop_mavproxy,
    twin_argv,
)
from uav_twin.twin.emulator.personality import ARDUPILOT, PX4

M = mavutil.mavlink
pytestmark = pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed (pip install MAVProxy)")

TWIN_SPEED = 20.0  # the twin alone runs at real time by default: sped up for the test
SITL_SPEED = {"ardupilot": 10.0, "px4": 5.0}  # ArduCopter --speedup, PX4 SIH's speed factor (a busy
# host starves a faster PX4 SIH into its sensor failsafes)
TAKEOFF_M = 20.0
#: simulated s the vehicle may take to be ready (ArduCopter's EKF uses GPS at ~42 s), to climb, to
#: return and land
READY_S, CLIMB_S, RTL_S = 150.0, 60.0, 240.0
#: simulated s the twin may take to be ready: MAVProxy asks for its streams (the EKF's among them) when
#: it has started, in wall time, while the twin's clock runs at TWIN_SPEED (a busy host delays MAVProxy)
TWIN_READY_S = 60.0 * TWIN_SPEED
PREFLIGHT_S = 60.0  # PX4: armed on the ground, COM_DISARM_PRFLT (10 s) and its land detector
#: m above home that are still the ground (PX4 SIH's altitude estimate jumps by up to 1.7 m)
GROUND_M = 2.0
SILENT_WALL_S = 60.0  # wall s without a message from the vehicle: it hung or died
#: simulated s a phase's mode and arming stand still before it is read, and the most it waits for that
SETTLE_S, SETTLE_MAX_S = 5.0, 30.0


@dataclass
class Seen:
    """What the side listener saw of the vehicle, on its clock (``sim`` = newest time_boot_ms, s)."""

    sim: float = 0.0
    armed: bool = False
    mode: int = -1
    relalt: float = 0.0
    ekf: int = 0
    home: bool = False
    system_status: int = 0
    max_relalt: float = 0.0
    lat: float = math.nan
    lon: float = math.nan
    amsl: float = math.nan  # m
    texts: list[str] = field(default_factory=list)
    modes: list[tuple[float, int, bool]] = field(default_factory=list)  # (sim s, custom_mode, armed)


class Side:
    """A pymavlink listener on MAVProxy's ``--out`` port: it only listens."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
        self.seen = Seen()
        self.heard = time.monotonic()
        self._rate: tuple[float, float] | None = None  # (wall s, sim s) when first heard

    def pump(self, wall_s: float) -> None:
        end = time.monotonic() + wall_s
        s = self.seen
        while True:
            msg = self.conn.recv_match(blocking=True, timeout=max(0.0, min(0.05, end - time.monotonic())))
            if msg is not None and msg.get_srcSystem() != 255 and msg.get_type() != "BAD_DATA":
                self.heard = time.monotonic()
                self._take(msg, s)
            if time.monotonic() >= end:
                return

    def _take(self, msg, s: Seen) -> None:
        t = msg.get_type()
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms:
            s.sim = max(s.sim, boot_ms / 1e3)
            if self._rate is None:
                self._rate = (time.monotonic(), s.sim)
        if t == "GLOBAL_POSITION_INT":
            s.relalt = msg.relative_alt / 1e3
            s.lat, s.lon, s.amsl = msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3
            if s.armed:
                s.max_relalt = max(s.max_relalt, s.relalt)
        elif t == "HEARTBEAT" and msg.type != M.MAV_TYPE_GCS:
            s.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            s.mode, s.system_status = msg.custom_mode, msg.system_status
            if not s.modes or s.modes[-1][1:] != (s.mode, s.armed):
                s.modes.append((s.sim, s.mode, s.armed))
        elif t == "EKF_STATUS_REPORT":
            s.ekf = msg.flags
        elif t == "HOME_POSITION":
            s.home = True
        elif t == "STATUSTEXT":
            s.texts.append(msg.text)

    def speed(self, asked: float) -> float:
        """Simulated s per wall s measured on the vehicle's clock so far (``asked`` until measurable)."""
        if self._rate is None or time.monotonic() - self._rate[0] < 2.0:
            return asked
        return max(0.1, (self.seen.sim - self._rate[1]) / (time.monotonic() - self._rate[0]))

    def until(self, done: Callable[[Seen], bool], sim_s: float, asked: float) -> bool:
        """Wait until ``done(seen)`` or the vehicle's clock moved on ``sim_s`` s; the wall guard: 3 times
        what those take at the measured speed, plus 30 s."""
        start = self.seen.sim or None  # the vehicle's clock at its first message, when none came yet
        wall_end = time.monotonic() + 30.0 + 3.0 * sim_s / self.speed(asked)
        while time.monotonic() < wall_end and time.monotonic() - self.heard < SILENT_WALL_S:
            if done(self.seen):
                return True
            if start is None and self.seen.sim:
                start = self.seen.sim
            if start is not None and self.seen.sim - start > sim_s:
                return False
            self.pump(0.1)
        return done(self.seen)


class MavProxy:
    """Headless MAVProxy, the vehicle's ground station: commands typed on its stdin, its console read
    line by line; everything the vehicle sends forwarded to ``out_port``.  It asks for ArduPilot's
    streams at 1 Hz of the vehicle's clock (``--streamrate 1``, MAVProxy's option for a slow link; its
    default 4 Hz is about 120 datagrams a simulated second, at 10x more than its UDP receive buffer
    holds for the fraction of a second a busy host leaves MAVProxy unscheduled: the text saying
    "Disarming motors" was among those dropped)."""

    def __init__(self, master: str, out_port: int, cwd: Path):
        self.proc = start_mavproxy(master, cwd, "--out", f"udp:127.0.0.1:{out_port}", "--streamrate", "1")
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:  # type: ignore[union-attr]
            self.lines.append(line)

    def type(self, *commands: str) -> None:
        self.proc.stdin.write("".join(c + "\n" for c in commands))  # type: ignore[union-attr]
        self.proc.stdin.flush()  # type: ignore[union-attr]

    def text(self) -> str:
        return "".join(self.lines)

    def close(self) -> None:
        stop_mavproxy(self.proc)
        self._reader.join(5)


@dataclass
class Phase:
    """What one part of a hand flight did: the modes it went through, the most it climbed above home,
    where it ended (height above home, m from home) and whether it ended disarmed."""

    modes: list[str]
    max_relalt: float
    final_relalt: float
    home_dist_m: float
    disarmed: bool
    texts: list[str]


def _ready(s: Seen, autopilot: str) -> bool:
    """May it fly: home set, ArduPilot's EKF using GPS, PX4's preflight checks passed (STANDBY)?"""
    if not s.home or s.sim <= 0 or not math.isfinite(s.amsl):
        return False
    return s.ekf & 0x33F == 0x33F if autopilot == "ardupilot" else s.system_status == M.MAV_STATE_STANDBY


class HandFlight:
    """A person at MAVProxy flying the vehicle at ``master``; ``asked``: the vehicle's speed-up;
    ``ready_s``: simulated s it may take to be ready to fly."""

    def __init__(self, master: str, side_port: int, cwd: Path, autopilot: str, asked: float, ready_s: float):
        self.side = Side(side_port)
        self.mp = MavProxy(master, side_port, cwd)
        self.autopilot, self.asked, self.ready_s = autopilot, asked, ready_s
        self.home = (math.nan, math.nan)
        self._phase_start = (0, 0)  # (modes seen, texts seen)

    def close(self) -> None:
        self.mp.close()
        self.side.conn.close()

    def ready(self) -> bool:
        ok = self.side.until(lambda s: _ready(s, self.autopilot), self.ready_s, self.asked)
        self.home = (self.side.seen.lat, self.side.seen.lon)
        return ok

    def wait(self, done: Callable[[Seen], bool], sim_s: float) -> bool:
        return self.side.until(done, sim_s, self.asked)

    def typed(self, command: str, done: Callable[[Seen], bool]) -> bool:
        """Type ``command`` until ``done`` (typed while MAVProxy is still busy it may go unread)."""
        for _ in range(10):
            self.mp.type(command)
            if self.wait(done, 5.0):
                return True
        return False

    def type(self, command: str) -> None:
        self.mp.type(command)

    def begin(self) -> None:
        """A phase begins: what it does is counted from now."""
        s = self.side.seen
        self._phase_start = (len(s.modes), len(s.texts))
        s.max_relalt = s.relalt

    def phase(self) -> Phase:
        """What the phase did, read once its mode and arming have stood still for :data:`SETTLE_S` of
        the vehicle's clock (at most :data:`SETTLE_MAX_S`): what it says of its disarm follows the
        HEARTBEAT that shows it, and PX4 leaves a mode it disarmed in a few seconds later (later on a
        busy host, or a HEARTBEAT later where the one that showed it was lost)."""
        s = self.side.seen
        called = s.sim
        self.wait(lambda s: s.sim - max(called, s.modes[-1][0] if s.modes else 0.0) >= SETTLE_S, SETTLE_MAX_S)
        names = [_mode_name(self.autopilot, m) for _t, m, _armed in s.modes[self._phase_start[0] :]]
        north = (s.lat - self.home[0]) * 111_320.0
        east = (s.lon - self.home[1]) * 111_320.0 * math.cos(math.radians(self.home[0]))
        texts = s.texts[self._phase_start[1] :]
        return Phase(names, s.max_relalt, s.relalt, math.hypot(north, east), not s.armed, texts)


def _mode_name(autopilot: str, custom_mode: int) -> str:
    p = ARDUPILOT if autopilot == "ardupilot" else PX4
    return p.mode_of(custom_mode) or str(custom_mode)


def _climbed(s: Seen) -> bool:
    return s.relalt > TAKEOFF_M - 0.5


def _climb(hf: HandFlight, takeoff: str) -> None:
    """``arm throttle``, then (once MAVProxy says ARMED) ``takeoff``, until it climbed to 20 m; armed
    again and told again when it disarmed on the ground first (the autopilot's on-the-ground
    auto-disarm: 10 s of its clock, half a wall second at the twin's speed on a busy host)."""
    for _ in range(3):
        hf.typed("arm throttle", lambda s: s.armed)
        hf.type(takeoff)
        hf.wait(lambda s: not s.armed or _climbed(s), CLIMB_S)
        if hf.side.seen.armed:
            return


def fly_ardupilot(hf: HandFlight) -> list[Phase]:
    """``mode guided``, ``arm throttle``, ``takeoff 20``, a few seconds there, ``mode rtl``, until it
    disarms."""
    guided = ARDUPILOT.modes["GUIDED"].custom_mode
    hf.begin()
    hf.typed("mode guided", lambda s: s.mode == guided)
    _climb(hf, f"takeoff {TAKEOFF_M:g}")
    hf.wait(lambda s: False, 5.0)
    hf.type("mode rtl")
    hf.wait(lambda s: not s.armed, RTL_S)
    return [hf.phase()]


def fly_px4(hf: HandFlight) -> list[Phase]:
    """MAVProxy's own ``takeoff H`` (H: 20 m above home, AMSL as PX4 reads it; MAVProxy sends lat / lon
    0, 0) once armed, until it disarms; then ``long NAV_TAKEOFF 0 0 0 nan nan nan H`` (lat / lon NaN:
    here), a few seconds there, ``long NAV_RETURN_TO_LAUNCH``, until it disarms.  (MAVProxy's ``mode``
    cannot switch PX4's modes: pymavlink's PX4 mode table holds tuples, not numbers.)"""
    height = hf.side.seen.amsl + TAKEOFF_M
    hf.begin()
    hf.typed("arm throttle", lambda s: s.armed)
    hf.type(f"takeoff {height:.1f}")
    hf.wait(lambda s: not s.armed, PREFLIGHT_S)
    first = hf.phase()
    hf.begin()
    _climb(hf, f"long NAV_TAKEOFF 0 0 0 nan nan nan {height:.1f}")
    hf.wait(lambda s: False, 5.0)
    hf.type("long NAV_RETURN_TO_LAUNCH")
    hf.wait(lambda s: not s.armed, RTL_S)
    return [first, hf.phase()]


def hand_flight(
    master: str, side_port: int, cwd: Path, autopilot: str, asked: float, ready_s: float = READY_S
) -> tuple[list[Phase], str]:
    """The hand flight of ``autopilot``'s vehicle at ``master`` (:func:`fly_ardupilot`, :func:`fly_px4`):
    its phases and MAVProxy's console."""
    hf = HandFlight(master, side_port, cwd, autopilot, asked, ready_s)
    try:
        assert hf.ready(), f"not ready to fly: {hf.side.seen}"
        phases = (fly_ardupilot if autopilot == "ardupilot" else fly_px4)(hf)
        return phases, hf.mp.text()
    finally:
        hf.close()


@contextlib.contextmanager
def twin(tmp_path: Path, autopilot: str) -> Iterator[int]:
    base = free_base_port(2)
    scenario = tmp_path / "scenario.toml"
    scenario.write_text("")
    proc = subprocess.Popen(
        twin_argv(1, base, scenario, "--speed", f"{TWIN_SPEED:g}", "--autopilot", autopilot),
        stdout=subprocess.DEVNULL,
    )
    try:
        yield base
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


def _fly_twin(tmp_path: Path, autopilot: str) -> tuple[list[Phase], str]:
    with twin(tmp_path, autopilot) as base:
        return hand_flight(
            f"udpin:127.0.0.1:{base}", base + 1, tmp_path, autopilot, TWIN_SPEED, ready_s=TWIN_READY_S
        )


def _fly_sitl(tmp_path: Path, autopilot: str) -> tuple[list[Phase], str]:
    from uav_twin.missions.sitl import SitlFleet
    from uav_twin.twin.model.scenario import Scenario

    build = sitl_build_or_skip(autopilot)
    s = Scenario()
    base = free_base_port(2)
    home = (s.site.origin_lat, s.site.origin_lon, s.site.origin_alt)
    with SitlFleet(
        build, [home], speedup=SITL_SPEED[autopilot], base_port=base, nice=sitl_nice(autopilot)
    ) as fleet:
        v = fleet.vehicles[0]
        return hand_flight(
            f"udpin:127.0.0.1:{v.port}", free_base_port(1), tmp_path, autopilot, SITL_SPEED[autopilot]
        )


#: what the real autopilots did in these flights (ArduCopter SITL 4.7.0-dev, PX4 SIH SITL): per phase,
#: the modes gone through (repeats merged), whether it climbed to 20 m above home, and the STATUSTEXTs
#: it said (ArduCopter's every time; PX4 SITL's come or not, a text repeated soon after is left out)
REAL = {
    "ardupilot": [(["GUIDED", "RTL"], True, ("Arming motors", "Disarming motors"))],
    "px4": [
        (["AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.LOITER"], False, ()),
        (["AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.RTL", "AUTO.LOITER"], True, ()),
    ],  # PX4 says "Armed by external command", "Disarmed by auto preflight disarming", "Disarmed by landing"
}


def _merged(names: list[str]) -> list[str]:
    return [n for k, n in enumerate(names) if k == 0 or names[k - 1] != n]


def check_as_the_real_one(autopilot: str, flown: tuple[list[Phase], str]) -> None:
    """Each phase went where the real autopilot went: its modes, 20 m above home or not off the ground,
    down at home and disarmed at its end, and what it said."""
    phases, console = flown
    assert len(phases) == len(REAL[autopilot]), console[-3000:]
    for ph, (modes, climbed, texts) in zip(phases, REAL[autopilot], strict=True):
        assert _merged(ph.modes) == modes, (ph, console[-3000:])
        if climbed:
            # PX4 SIH overshoots ~1.4 m (up to 2.8 m measured on a busy host); far from AMSL or 0
            assert TAKEOFF_M - 0.6 <= ph.max_relalt <= TAKEOFF_M + 4.0, ph
            assert ph.home_dist_m < 3.0, ph
        else:
            assert ph.max_relalt < GROUND_M, ph
        assert ph.disarmed and abs(ph.final_relalt) < GROUND_M, ph
        for t in texts:  # as the listener or MAVProxy heard it (a busy host's UDP loses a datagram)
            assert any(x.startswith(t) for x in ph.texts) or f"AP: {t}" in console, (t, ph)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_hand_flight_on_the_twin_goes_where_the_real_autopilot_goes(tmp_path, autopilot):
    check_as_the_real_one(autopilot, _fly_twin(tmp_path, autopilot))


@pytest.mark.sitl
@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_hand_flight_on_sitl(tmp_path, autopilot):
    """The same hand flight on the SITL build: what :data:`REAL` holds (skipped without a build)."""
    check_as_the_real_one(autopilot, _fly_sitl(tmp_path, autopilot))


if __name__ == "__main__":  # a measurement: python tests/test_hand_flight.py twin|sitl ardupilot|px4
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        fly = _fly_twin if sys.argv[1] == "twin" else _fly_sitl
        phases, console = fly(Path(d), sys.argv[2])
        for ph in phases:
            print(ph)
        print(console[-3000:])
