"""The twin's timing: ``ideal`` moves take distance / speed, ``autopilot`` adds what the personality's
autopilot takes beyond it (spin-up, settling, the start of a landing), and the executor expects
exactly what the twin it flies does, in simulated time."""

from __future__ import annotations

import json
import math
import subprocess

import pytest

from support import free_base_port, run_argv
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.dialects import ARDUPILOT, PX4, flown_by_twin, uav_mission
from uav_twin.twin.emulator.mission import NAV_DELAY, NAV_LAND, NAV_TAKEOFF, NAV_WAYPOINT, MissionItem
from uav_twin.twin.emulator.vehicle import Vehicle
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import Scenario

#: 2 UAVs, 4 h: take-offs, a landing inside the mission and a take-off after it, a final landing
SCHED = [[1, 2], [0, 2], [1, 0], [0, 0]]


def _item(seq: int, cmd: int, alt: float = 0.0, local: tuple[float, float] | None = None) -> MissionItem:
    return MissionItem(seq, 6, cmd, 0, 1, 0.0, 0.0, 0.0, 0.0, 0, 0, alt, local=local, rel_alt=alt)


def _reach_times(v: Vehicle, t_end: float, step: float = 0.05) -> dict[int, float]:
    """Fly ``v`` to ``t_end`` in steps of ``step`` simulated s: when each item was first reached."""
    out: dict[int, float] = {}
    while v.t < t_end:
        v.advance(v.t + step)
        for e in v.outbox:
            if e[0] == "reached":
                out.setdefault(e[1], v.t)
        v.outbox.clear()
    return out


def _fly(autopilot: str, timing: str) -> tuple[Vehicle, dict[int, float]]:
    """Take off to 40 m, 60 m east, land, take off again (armed since the landing): reach times."""
    s = Scenario()
    d = {"px4": PX4, "ardupilot": ARDUPILOT}[autopilot]
    params = {"COM_DISARM_PRFLT": -1.0, "MPC_TKO_RAMP_T": 1.0} if autopilot == "px4" else {}
    if autopilot == "ardupilot":
        params = {"DISARM_DELAY": 0.0, "MIS_OPTIONS": 4.0}  # a landing inside the mission goes on
    v = Vehicle(s, 0, autopilot=autopilot, params=params, timing=timing)
    hx, hy = v.home
    f = v.p.first_item
    items = [_item(0, NAV_WAYPOINT)] if f else []
    items += [
        _item(f, NAV_TAKEOFF, 40.0, (hx, hy)),
        _item(f + 1, NAV_WAYPOINT, 40.0, (hx + 60.0, hy)),
        _item(f + 2, NAV_LAND, 0.0, (hx + 60.0, hy)),
        _item(f + 3, d.retakeoff, 40.0, (hx + 60.0, hy)),
    ]
    v.set_mission(items)
    if autopilot == "ardupilot":
        assert v.set_mode("GUIDED") == 0 and v.arm(True) == 0 and v.mission_start(0, 0) == 0
    else:
        assert v.mission_start(0, len(items) - 1) == 0
    return v, _reach_times(v, 200.0)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_autopilot_timing_adds_the_measured_overheads(autopilot: str) -> None:
    s = Scenario()
    d = {"px4": PX4, "ardupilot": ARDUPILOT}[autopilot]
    v, ideal = _fly(autopilot, "ideal")
    _v, real = _fly(autopilot, "autopilot")
    up, dn, lv = 40.0 / s.airframe.v_up, 40.0 / s.airframe.v_dn, 60.0 / s.airframe.v_lv
    f = v.p.first_item
    assert sorted(ideal) == sorted(real) == [f, f + 1, f + 2, f + 3]
    # ideal: distance / speed; the land detector either way
    assert ideal[f] == pytest.approx(up, abs=0.06)
    assert ideal[f + 1] - ideal[f] == pytest.approx(lv, abs=0.06)
    assert ideal[f + 2] - ideal[f + 1] == pytest.approx(dn + v.timing.land_complete_s, abs=0.06)
    assert ideal[f + 3] - ideal[f + 2] == pytest.approx(up, abs=0.06)
    # autopilot: each move as the dialect expects it (the take-off after the landing: no spin-up)
    assert real[f] == pytest.approx(up + d.extra_s("takeoff"), abs=0.06)
    assert real[f + 1] - real[f] == pytest.approx(lv + d.extra_s("goto"), abs=0.06)
    assert real[f + 2] - real[f + 1] == pytest.approx(dn + d.extra_s("land"), abs=0.06)
    assert real[f + 3] - real[f + 2] == pytest.approx(up + d.extra_s("takeoff", math.inf), abs=0.06)
    assert d.extra_s("takeoff") > d.extra_s("takeoff", math.inf) > 0.0


def test_the_executor_expects_what_the_embedded_twin_flies(tmp_path) -> None:
    plan = tmp_path / "p.json"
    demo_plan(SCHED, spread_m=40.0, **{"service.p_min": 0.3}).save(plan)
    for autopilot in ("px4", "ardupilot"):
        for timing in ("ideal", "autopilot"):
            out = tmp_path / f"{autopilot}-{timing}" / "day.mcap"
            flags = ("--speed", "max", "--twin-autopilot", autopilot, "--twin-timing", timing)
            argv = run_argv(plan, out, "--base-port", str(free_base_port(2)), *flags)
            r = subprocess.run(argv, capture_output=True, text=True, timeout=120)
            assert r.returncode == 0, r.stderr[-2000:]
            s = json.loads((out.parent / "summary.json").read_text())
            timing_rows = [t for u in s["uavs"] for t in u["timing"]]
            assert all(u["items_reached"] == u["items"] for u in s["uavs"])
            late = [t for t in timing_rows if abs(t[3] - t[2]) > 1.0]
            assert timing_rows and not late, (autopilot, timing, late)


def test_flown_by_twin_and_bad_timing() -> None:
    assert flown_by_twin(PX4, "autopilot").extra_s("takeoff") == PX4.extra_s("takeoff") > 0
    ideal = flown_by_twin(PX4, "ideal")
    assert ideal.extra_s("takeoff") == ideal.extra_s("goto") == 0.0
    assert ideal.extra_s("land") == PX4.timing.land_complete_s  # the land detector stays
    with pytest.raises(UavTwinError, match="--timing: expected one of ideal, autopilot"):
        Vehicle(Scenario(), 0, timing="fast")


def test_the_spool_up_counts_from_arming() -> None:
    """A take-off long after arming (PX4: MISSION_START arms, a ground wait first) does not wait for
    the spool-up; the executor expects the same: the spin-up only for a take-off at the start."""
    s = Scenario()
    v = Vehicle(s, 0, params={"COM_DISARM_PRFLT": -1.0, "MPC_TKO_RAMP_T": 1.0}, timing="autopilot")
    hx, hy = v.home
    delay = MissionItem(0, 2, NAV_DELAY, 0, 1, 30.0, -1.0, -1.0, -1.0, 0, 0, 0.0)
    v.set_mission([delay, _item(1, NAV_TAKEOFF, 40.0, (hx, hy))])
    assert v.mission_start(0, 1) == 0
    t = _reach_times(v, 100.0)
    assert t[1] - t[0] == pytest.approx(40.0 / s.airframe.v_up + PX4.extra_s("takeoff", math.inf), abs=0.06)
    assert PX4.extra_s("takeoff") - PX4.extra_s("takeoff", math.inf) == pytest.approx(PX4.timing.spinup_s)
    plan = demo_plan([[1, 0], [1, 1]], spread_m=40.0)  # uav0 takes off at 00:00, uav1 at 01:00
    first = [next(it for it in uav_mission(plan, i, PX4) if it.command == NAV_TAKEOFF) for i in (0, 1)]
    up = s.levels.serve / s.airframe.v_up
    assert first[0].expect_s == pytest.approx(up + PX4.extra_s("takeoff"))
    assert first[1].expect_s == pytest.approx(3600.0 + up + PX4.extra_s("takeoff", math.inf))
