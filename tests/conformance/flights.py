"""Flight scripts shared by the conformance cases: the speeds both sides fly, starting a mission, and
what a flight looked like (reach times from the start, arming and mode transitions, altitudes)."""

from __future__ import annotations

import math
from typing import Any

from conftest import tolerance, vehicle
from station import M, Station

REAL = M.MAV_PARAM_TYPE_REAL32
#: the SITL builds' defaults, set on both sides (the twin's defaults are its scenario's speeds)
PX4_SPEEDS = (
    ("MPC_Z_VEL_MAX_UP", 3.0),
    ("MPC_Z_VEL_MAX_DN", 1.5),
    ("MPC_Z_V_AUTO_UP", 3.0),
    ("MPC_Z_V_AUTO_DN", 1.5),
    ("MPC_XY_CRUISE", 5.0),
    ("MPC_LAND_SPEED", 1.2),
    ("MPC_TKO_SPEED", 1.5),
)
AP_SPEEDS = (
    ("WPNAV_SPEED_UP", 250.0, REAL),
    ("WPNAV_SPEED_DN", 150.0, REAL),
    ("WPNAV_SPEED", 500.0, REAL),
    ("LAND_SPEED", 100.0, M.MAV_PARAM_TYPE_INT16),
)


def px4_speeds(gs: Station) -> None:
    for name, value in PX4_SPEEDS:
        assert _set(gs, name, value, REAL), name


def ap_speeds(gs: Station, extra: tuple = ()) -> None:
    for name, value, ptype in (*AP_SPEEDS, *extra):
        assert _set(gs, name, value, ptype), name


def _set(gs: Station, name: str, value: float, ptype: int) -> bool:
    """PARAM_SET until echoed or read back with the value (PX4 does not always echo a set that
    changes nothing)."""
    for _ in range(3):
        if gs.set_param(name, value, ptype, settle_s=0.0):
            return True
        pv = gs.get_param(name, tries=1)
        if pv is not None and pv.param_value == value:
            return True
    return False


def north(gs: Station, m: float = 0.0) -> tuple[int, int]:
    """(lat, lon) degE7 ``m`` metres north of where the vehicle is (PX4 flies to lat = lon = 0 if
    told so: every position item names its position)."""
    return gs.state["lat"] + round(m / 111_319.5 * 1e7), gs.state["lon"]


def px4_start(gs: Station, n: int) -> int | None:
    """MISSION_START(0, n - 1), asked again while PX4 still checks the fresh upload (DENIED)."""
    for _ in range(20):
        res = gs.command(M.MAV_CMD_MISSION_START, 0, n - 1)
        if res == M.MAV_RESULT_ACCEPTED:
            return res
        gs.wait_sim(1.0)
    return res


def fly(autopilot: str, kind: str, script) -> Any:
    """``script(station)`` on a fresh vehicle of ``kind``."""
    with vehicle(kind, autopilot) as gs:
        return script(gs)


def flight(gs: Station, t0: float) -> dict[str, Any]:
    """The flight since simulated ``t0``: first reach times, arming changes, MISSION_CURRENT changes
    (times in simulated s from ``t0``)."""
    o = gs.obs
    reached = [(t - t0, seq) for seq, t in o.reached if t >= t0 - 1e-6]
    armed = _changes([(t - t0, a) for t, _c, a in o.modes if t >= t0 - 1e-6])
    return {
        "reached": reached,
        "armed": armed,
        "current": _changes([(t - t0, (seq, state)) for t, seq, state in o.currents if t >= t0 - 1e-6]),
        # when it armed (from the start) and disarmed (from the last MISSION_ITEM_REACHED before)
        "arming": [
            (t if a else t - max([r for r, _q in reached if r <= t + 1e-6], default=0.0), a) for t, a in armed
        ],
    }


def _changes(seq: list[tuple[float, Any]]) -> list[tuple[float, Any]]:
    out: list[tuple[float, Any]] = []
    for t, v in seq:
        if not out or out[-1][1] != v:
            out.append((t, v))
    return out


def same_times(
    twin: list[tuple[float, Any]], sitl: list[tuple[float, Any]], what: str, legs: bool = True
) -> None:
    """The same events in the same order (``(time, event)`` pairs, simulated s), each time within
    :func:`conftest.tolerance` of the SITL's: the time from the event before (``legs``), or the
    time itself."""
    assert [v for _t, v in twin] == [v for _t, v in sitl], f"{what}: twin {twin}\n sitl {sitl}"
    assert twin, f"{what}: nothing happened"
    ta0 = tb0 = 0.0
    for (ta, v), (tb, _v) in zip(twin, sitl, strict=True):
        da, db = ta - ta0, tb - tb0
        assert abs(da - db) <= tolerance(db), f"{what} {v}: twin {da:.1f} s, sitl {db:.1f} s"
        if legs:
            ta0, tb0 = ta, tb


def when(events: list[tuple[float, Any]], value: Any) -> float:
    """The time of the first event ``value`` (inf: none)."""
    return next((t for t, v in events if v == value), math.inf)
