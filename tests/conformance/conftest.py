"""Conformance of the twin's personalities with the real autopilots' SITL builds.

Every case runs the same scripted ground station (:mod:`station`) against a twin vehicle of
one personality and against the matching SITL build, and compares what the ground station observed.
The SITL builds are looked for where :func:`uav_twin.missions.sitl.find_build` looks
(``UAV_TWIN_SITL_DIR``, ``shared/sitl`` beside the project); without one, the cases of that
autopilot are skipped with one line saying how to point at one.

Vehicles: :func:`vehicle` starts one (``"twin"`` or ``"sitl"``) at the scenario's origin, waits
until it may fly, and gives its :class:`station.Station`.  SITL speeds: :data:`SPEEDUP` (ArduCopter
``--speedup 50``, about 50x; PX4 SIH speed factor 10, about 9x, at :func:`support.sitl_nice`: the
cases run alone, see tests/conftest.py); the twin runs at :data:`TWIN_SPEED`, with its personality's
measured timing (``timing="autopilot"``).
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

_HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(_HERE), str(_HERE.parent)]  # station.py here, support.py in tests/

from station import M, Station  # noqa: E402

from support import free_base_port, sitl_build_or_skip, sitl_nice  # noqa: E402
from uav_twin.missions.sitl import SitlFleet  # noqa: E402
from uav_twin.twin.emulator.fleet import FleetEmulator  # noqa: E402
from uav_twin.twin.model.scenario import Scenario  # noqa: E402

AUTOPILOTS = ("px4", "ardupilot")
SPEEDUP = {"px4": 10.0, "ardupilot": 50.0}
TWIN_SPEED = 30.0
#: wall s each wait on the twin lasts at least: its clock is the wall clock times its speed, and a busy
#: host delays its answers on it
TWIN_MIN_WALL_S = 1.0
#: simulated s from the first message to ready (PX4 SIH: ~15 s; ArduCopter: its EKF uses GPS at ~42 s)
READY_S = {"px4": 120.0, "ardupilot": 150.0}

#: PX4's high-rate default streams, turned off (ATTITUDE, HIGHRES_IMU, ODOMETRY, ...)
_PX4_NOISY = (30, 31, 105, 331, 32, 141, 132, 83, 85, 36, 74, 230, 12901, 12902, 241, 65, 62, 29)
#: what every ground station reads, Hz of simulated time
STREAMS = (
    (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5.0),
    (M.MAVLINK_MSG_ID_SYSTEM_TIME, 2.0),
    (M.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
    (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2.0),
    (M.MAVLINK_MSG_ID_GPS_RAW_INT, 1.0),
    (M.MAVLINK_MSG_ID_HOME_POSITION, 1.0),
    (M.MAVLINK_MSG_ID_MISSION_CURRENT, 2.0),
    (M.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 1.0),
)


def sitl_build(autopilot: str):
    """The SITL build of ``autopilot``, or a skip with one line saying how to point at one."""
    return sitl_build_or_skip(autopilot)


def ready(gs: Station, autopilot: str, sim_s: float) -> None:
    """Wait for the first HEARTBEAT, ask for the streams, wait until the vehicle may fly (within
    ``sim_s`` simulated seconds of the vehicle's clock)."""
    assert gs.until(lambda: gs.target is not None, sim_s), "no HEARTBEAT"
    if autopilot == "px4":
        for mid in _PX4_NOISY:
            gs.set_interval(mid, 0.0)
    for mid, hz in STREAMS:
        gs.set_interval(mid, hz)
    st = gs.state

    def flyable() -> bool:
        if st["fix"] < 3 or st["home"] is None or gs.hb is None:
            return False
        if autopilot == "ardupilot":
            return st["ekf"] & 0x33F == 0x33F
        return gs.hb.system_status == M.MAV_STATE_STANDBY

    assert gs.until(flyable, sim_s), f"not ready: {st} {gs.hb}"


@contextlib.contextmanager
def vehicle(kind: str, autopilot: str, twin_speed: float = TWIN_SPEED) -> Iterator[Station]:
    """One ready vehicle: a twin of personality ``autopilot`` (at ``twin_speed``) or its SITL build
    (``kind``)."""
    s = Scenario()
    base = free_base_port(1)
    home = (s.site.origin_lat, s.site.origin_lon, s.site.origin_alt)
    with contextlib.ExitStack() as stack:
        if kind == "twin":
            stack.enter_context(
                FleetEmulator(
                    s, n_uavs=1, base_port=base, speed=twin_speed, autopilot=autopilot, timing="autopilot"
                )
            )
            gs = Station(base, twin_speed, min_wall_s=TWIN_MIN_WALL_S)
        else:
            build = sitl_build(autopilot)
            speedup = SPEEDUP[autopilot]
            fleet = stack.enter_context(
                SitlFleet(build, [home], speedup=speedup, base_port=base, nice=sitl_nice(autopilot))
            )
            v = fleet.vehicles[0]
            gs = Station(v.port, speedup, remote=v.remote)
        stack.callback(gs.close)
        ready(gs, autopilot, READY_S[autopilot])
        yield gs


@pytest.fixture(scope="module")
def ground(request: pytest.FixtureRequest) -> Iterator[dict[str, Station]]:
    """A twin and a SITL vehicle of the autopilot ``request.param`` (parametrize with
    ``indirect=True``), kept for the cases on the ground of one module: ``{"twin": ..., "sitl": ...}``.
    pytest runs a module's cases of one autopilot together, so only one SITL build runs at a time."""
    autopilot = request.param
    sitl_build(autopilot)  # skip before starting anything
    with vehicle("twin", autopilot) as twin, vehicle("sitl", autopilot) as sitl:
        yield {"twin": twin, "sitl": sitl}


def tolerance(sitl_s: float) -> float:
    """How far (simulated s) the twin's time between two events may be from the SITL's (``sitl_s``):
    3 s + 10 %.  The twin flies with its personality's measured overheads (``timing="autopilot"``:
    spin-up, settling after a move, the start of a landing, the land detector), as constant times;
    the autopilot's own vary with the leg (speeding up over a short leg takes longer than over a
    long one) and with when its estimate settles."""
    return 3.0 + 0.1 * abs(sitl_s)
