"""The emulated vehicle without sockets: exact energy against twin.model.physics, missions, failsafe."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from support import DAY_PARAMS, PX4_DISARM_AFTER_TOUCHDOWN_S, schedule_mission
from uav_twin.twin.emulator.clock import SimClock, parse_speed
from uav_twin.twin.emulator.vehicle import (
    DO_CHANGE_SPEED,
    LANDED_IN_AIR,
    LANDED_ON_GROUND,
    MS_COMPLETE,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    MissionItem,
    Vehicle,
)
from uav_twin.twin.model import physics as ph
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import Scenario


def items_from(tuples: list[tuple]) -> list[MissionItem]:
    out = []
    for seq, (cmd, frame, p1, p2, p3, p4, x, y, z) in enumerate(tuples):
        out.append(MissionItem(seq, frame, cmd, 0, 1, p1, p2, p3, p4, x, y, z, local=None, rel_alt=float(z)))
    return out


def run_schedule(s: Scenario, schedule: list[int]) -> tuple[list[float], Vehicle]:
    v = Vehicle(s, 0, params=DAY_PARAMS)
    v.set_mission(items_from(schedule_mission(s, schedule)))
    v.start_mission(0)
    out = []
    for h in range(1, len(schedule) + 1):
        v.advance(h * 3600.0)
        out.append(v.battery_wh)
    return out, v


def table_battery(s: Scenario, schedule: list[int]) -> tuple[list[float], float]:
    tab = ph.transition_table(s)
    e = s.battery.initial_wh
    prev = 0
    out, low = [], e
    for h, a in enumerate(schedule):
        e, _stored, _used, e_low = tab.step(h, prev, a, e)
        e, e_low = float(e), float(e_low)
        low = min(low, e_low)
        out.append(e)
        prev = a
    return out, low


def test_charge_day_matches_physics_each_hour() -> None:
    s = Scenario()
    sched = [0] * 6 + [2] * 8 + [1] * 2 + [0] * 8
    got, v = run_schedule(s, sched)
    want, low = table_battery(s, sched)
    assert low > 0
    np.testing.assert_allclose(got, want, atol=0.1)
    assert v.mission_state == MS_COMPLETE
    assert not v.armed and v.alt == 0.0 and v.level == 0
    assert v.spilled_wh > 0  # the battery filled up around noon
    # bookkeeping closes: final = initial + stored harvest - used
    assert v.battery_wh == pytest.approx(s.battery.initial_wh + v.harvested_wh - v.used_wh, abs=1e-6)


def test_phase_energies_exact() -> None:
    s = Scenario()
    v = Vehicle(s, 2, params=DAY_PARAMS)
    assert v.home == (2 * s.site.home_spacing_m, 0.0)
    v.set_mission(items_from(schedule_mission(s, [0, 0, 2, 2, 0])))
    v.start_mission(0)
    v.advance(2 * 3600.0)
    assert v.battery_wh == s.battery.initial_wh and v.armed and v.alt == 0.0  # armed at 02:00 sharp
    climb_s = float(ph.transit_time(s, 0, 2))
    v.advance(2 * 3600.0 + climb_s)
    assert v.level == 2 and v.alt == pytest.approx(s.levels.charge)
    assert v.battery_wh == pytest.approx(s.battery.initial_wh - float(ph.transit_energy(s, 0, 2)), abs=1e-9)
    e_arr = v.battery_wh
    t1 = 3 * 3600.0  # 03:00 - no sun: hover only
    v.advance(t1)
    assert v.battery_wh == pytest.approx(e_arr - ph.hover_power(s) * (t1 - 7200 - climb_s) / 3600, abs=1e-9)


def test_harvest_interval_exact_when_not_full() -> None:
    s = Scenario().override(**{"battery.initial_wh": 200.0})
    v = Vehicle(s, 0, params=DAY_PARAMS)
    v.set_mission(items_from(schedule_mission(s, [0] * 8 + [2] * 3)))
    v.start_mission(0)
    v.advance(8 * 3600.0)
    climb_s = float(ph.transit_time(s, 0, 2))
    t_arr = 8 * 3600.0 + climb_s
    v.advance(t_arr)
    e0 = v.battery_wh
    v.advance(10.5 * 3600.0)
    gain = float(ph.harvest_energy(s, t_arr / 3600, 10.5)) - ph.hover_power(s) * (10.5 * 3600 - t_arr) / 3600
    assert v.battery_wh == pytest.approx(e0 + gain, abs=1e-6)
    assert v.harvest_power_now() == pytest.approx(float(ph.harvest_power(s, 10.5)))


@settings(max_examples=25, deadline=None)
@given(st.lists(st.sampled_from([0, 1, 2]), min_size=24, max_size=24))
def test_random_schedules_match_table(schedule: list[int]) -> None:
    s = Scenario()
    want, low = table_battery(s, schedule)
    if low <= 0.5:
        return  # runs empty: covered by the failsafe test
    got, _v = run_schedule(s, schedule)
    np.testing.assert_allclose(got, want, atol=0.1)


def test_cloudy_day_matches_table() -> None:
    cf = tuple(float(x) for x in np.linspace(0.2, 1.0, 24))
    s = Scenario().override(**{"solar.cloud_factor": cf, "battery.initial_wh": 300.0})
    sched = [0] * 7 + [2] * 10 + [0] * 7
    got, _ = run_schedule(s, sched)
    want, low = table_battery(s, sched)
    assert low > 0
    np.testing.assert_allclose(got, want, atol=0.1)


def test_empty_battery_fails_safe_never_below_zero() -> None:
    s = Scenario().override(**{"battery.initial_wh": 100.0})
    v = Vehicle(s, 0)
    v.set_mission(items_from(schedule_mission(s, [1] * 3)))  # serve at night for 3 h
    v.start_mission(0)
    v.advance(3 * 3600.0)
    climb_s = float(ph.transit_time(s, 0, 1))
    e_up = 100.0 - float(ph.transit_energy(s, 0, 1))
    t_empty = climb_s + e_up * 3600 / ph.hover_power(s)
    assert v.failed and v.battery_wh == 0.0
    assert v.used_wh == pytest.approx(100.0, abs=1e-9)
    texts = [e for e in v.outbox if e[0] == "text"]
    assert any("Battery empty" in e[2] for e in texts)
    assert v.alt == 0.0 and not v.armed and v.mode == "AUTO.LAND"
    assert v.deficit_wh == pytest.approx(
        s.levels.serve / s.airframe.v_dn * ph.descent_power(s) / 3600, rel=1e-9
    )
    assert v.arm(True) != 0  # arming denied
    assert t_empty < 3600


def test_mission_items_and_positions() -> None:
    s = Scenario()
    v = Vehicle(s, 0)
    items = [
        MissionItem(0, 6, NAV_TAKEOFF, 0, 1, 0, 0, 0, 0, 0, 0, 50.0, rel_alt=50.0),
        MissionItem(
            1, 6, NAV_WAYPOINT, 0, 1, 30.0, 0, 0, 0, 1, 1, 100.0, local=(600.0, 800.0), rel_alt=100.0
        ),
        MissionItem(2, 6, NAV_LOITER_TIME, 0, 1, 60.0, 0, 0, 0, 0, 0, 100.0, rel_alt=100.0),
        MissionItem(3, 6, NAV_LOITER_TIME, 0, 1, 120.0, 0, 0, 0, 0, 0, 100.0, rel_alt=100.0),
        MissionItem(4, 6, NAV_LAND, 0, 1, 0, 0, 0, 0, 1, 1, 0.0, local=(0.0, 0.0)),
    ]
    v.set_mission(items)
    v.start_mission(0)
    v.advance(50 / 4 - 1)
    assert v.landed_state != LANDED_ON_GROUND and v.vertical and v.level is None
    v.advance(50 / 4 + 1)  # climbing 50 -> 100 now
    assert v.current == 1
    t_wp = 100 / 4 + 1000 / 6
    v.advance(t_wp - 1)
    assert v.alt == pytest.approx(100.0) and v.velocity[2] == 0.0
    v.advance(t_wp + 1)
    assert (v.x, v.y) == pytest.approx((600.0, 800.0)) and v.landed_state == LANDED_IN_AIR
    assert math.degrees(v.heading) == pytest.approx(math.degrees(math.atan2(600.0, 800.0)))
    v.advance(t_wp + 30 + 60 + 120 - 1)
    assert v.current == 3
    t_down = t_wp + 210 + 1000 / 6 + 100 / 4
    v.advance(t_down + 1)
    assert (v.x, v.y, v.alt) == pytest.approx((0.0, 0.0, 0.0)) and v.armed  # the land detector
    v.advance(t_down + PX4_DISARM_AFTER_TOUCHDOWN_S + 1e-6)
    assert not v.armed
    assert v.mission_state == MS_COMPLETE
    reached = [e[1] for e in v.outbox if e[0] == "reached"]
    assert reached == [0, 1, 2, 3, 4]


def test_delay_time_of_day_and_past() -> None:
    """ArduPilot waits for hh:mm:ss of its UTC, and for the next day when that time has passed;
    PX4 takes only the seconds form (a time of day completes at once).  On a site kept in UTC the
    vehicle's UTC is the plan's time; on the default site (America/New_York, UTC-4 in June) hour h
    local is h + 4 UTC."""
    s = Scenario().override(**{"site.timezone": "UTC"})
    tod = [
        MissionItem(1, 2, NAV_DELAY, 0, 1, -1, 5, 30, 15, 0, 0, 0.0),
        MissionItem(2, 2, NAV_DELAY, 0, 1, -1, 1, 0, 0, 0, 0, 0.0),  # already past: the next day
        MissionItem(3, 6, NAV_TAKEOFF, 0, 1, 0, 0, 0, 0, 0, 0, 10.0, rel_alt=10.0),
    ]
    home = MissionItem(0, 0, NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 0, 0, 0.0)
    v = Vehicle(s, 0, autopilot="ardupilot", params={"DISARM_DELAY": 0})
    v.set_mission([home, *tod])
    assert v.set_mode("GUIDED") == 0 and v.arm(True) == 0
    assert v.start_mission(None) == 0 and v.mode == "AUTO"
    v.advance(5 * 3600 + 30 * 60 + 14.9)
    assert v.current == 1 and v.armed and v.alt == 0.0
    v.advance(5 * 3600 + 30 * 60 + 15.5)
    assert v.current == 2 and ("text", 6, f"Delaying {86400 - 4 * 3600 - 30 * 60 - 15} sec") in v.outbox
    v.advance(25 * 3600 - 0.1)
    assert v.current == 2
    v.advance(25 * 3600 + 1.0)
    assert v.current == 3 and v.armed and v.alt == pytest.approx(4.0)
    px4 = Vehicle(s, 0, params=DAY_PARAMS)
    px4.set_mission([dataclasses.replace(it, seq=k) for k, it in enumerate(tod)])
    px4.start_mission(0)
    px4.advance(1.0)
    assert px4.current == 2 and px4.alt == pytest.approx(4.0)
    local = Vehicle(Scenario(), 0, autopilot="ardupilot", params={"DISARM_DELAY": 0})
    local.set_mission([home, *tod])
    assert local.set_mode("GUIDED") == 0 and local.arm(True) == 0 and local.start_mission(None) == 0
    local.advance(1 * 3600 + 30 * 60 + 14.9)  # 05:30:15 UTC is 01:30:15 EDT, the site's time
    assert local.current == 1
    local.advance(1 * 3600 + 30 * 60 + 15.5)
    assert local.current == 2


def test_commands_and_modes() -> None:
    s = Scenario()
    v = Vehicle(s, 0)
    # disarmed, as PX4: ACCEPTED into AUTO.TAKEOFF, on the ground (arming then takes off)
    assert v.takeoff(10.0) == 0 and v.mode == "AUTO.TAKEOFF" and not v.armed and v.alt == 0.0
    assert v.arm(True) == 0 and v.armed
    assert v.takeoff(10.0) == 0 and v.mode == "AUTO.TAKEOFF"
    v.advance(10.0)
    assert v.alt == pytest.approx(10.0) and v.mode == "AUTO.LOITER"
    assert v.arm(False) != 0  # in the air
    assert v.land() == 0
    v.advance(20.0)
    assert v.alt == 0.0 and not v.armed
    assert v.set_mode("OFFBOARD") != 0
    assert v.start_mission(None) != 0  # no mission


def test_clock() -> None:
    c = SimClock("2026-06-21", 3600.0, start_paused=True)
    assert c.now() == 0.0 and c.paused
    assert c.epoch_unix == 1782000000.0
    c.resume()
    assert not c.paused
    m = SimClock("2026-06-21", None)
    m.set_limit(50.0)
    m.advance_to(100.0)
    assert m.now() == 50.0 and m.at_limit
    assert parse_speed("max") is None and parse_speed("720") == 720.0
    for bad in ("0", "-1", "fast", "nan", "inf"):
        with pytest.raises(UavTwinError):
            parse_speed(bad)
    assert math.isinf(c.wall_until(1e9)) is False


def test_rtl_and_change_speed_items() -> None:
    s = Scenario()
    v = Vehicle(s, 1)
    hx = s.site.home_spacing_m
    v.set_mission(
        [
            MissionItem(0, 6, NAV_TAKEOFF, 0, 1, 0, 0, 0, 0, 0, 0, 40.0, rel_alt=40.0),
            MissionItem(1, 2, DO_CHANGE_SPEED, 0, 1, 1, 3.0, -1, 0, 0, 0, 0.0),
            MissionItem(2, 2, DO_CHANGE_SPEED, 0, 1, 2, 8.0, -1, 0, 0, 0, 0.0),
            MissionItem(
                3, 6, NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 1, 1, 80.0, local=(hx + 300.0, 0.0), rel_alt=80.0
            ),
            MissionItem(4, 2, NAV_RETURN_TO_LAUNCH, 0, 1, 0, 0, 0, 0, 0, 0, 0.0),
        ]
    )
    v.start_mission(0)
    t_wp = 40 / 4 + 40 / 8 + 300 / 3
    v.advance(t_wp)
    assert (v.x, v.alt) == pytest.approx((hx + 300.0, 80.0))
    used = v.used_wh
    want = (
        ph.climb_power(s) * 10 / 3600
        + float(ph.total_power(s, 0, 8.0)) * 5 / 3600
        + float(ph.total_power(s, 3.0, 0)) * 100 / 3600
    )
    assert used == pytest.approx(want, abs=1e-9)
    v.advance(t_wp + 100 + 20 + PX4_DISARM_AFTER_TOUCHDOWN_S + 1e-6)
    assert (v.x, v.y, v.alt) == pytest.approx((hx, 0.0, 0.0)) and not v.armed
    assert v.mission_state == MS_COMPLETE


def test_second_day_harvest_exact() -> None:
    s = Scenario().override(**{"battery.initial_wh": 300.0})
    v = Vehicle(s, 0, params=DAY_PARAMS)
    v.set_mission(
        [
            MissionItem(0, 2, NAV_DELAY, 0, 1, 30 * 3600.0, 0, 0, 0, 0, 0, 0.0),
            MissionItem(1, 6, NAV_TAKEOFF, 0, 1, 0, 0, 0, 0, 0, 0, s.levels.charge, rel_alt=s.levels.charge),
        ]
    )
    v.start_mission(0)
    t_arr = 30 * 3600.0 + float(ph.transit_time(s, 0, 2))
    v.advance(t_arr)
    e0 = v.battery_wh
    v.advance(34 * 3600.0)  # 10:00 on day 2
    want = (
        e0 + float(ph.harvest_energy(s, t_arr / 3600, 34.0)) - ph.hover_power(s) * (34 * 3600 - t_arr) / 3600
    )
    assert v.battery_wh == pytest.approx(min(want, s.battery.capacity_wh), abs=1e-6)
