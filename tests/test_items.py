"""Plan -> steps -> each autopilot's mission items (missions.items, missions.dialects)."""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from zoneinfo import ZoneInfo

import pymap3d
import pytest

from uav_twin.missions.demo import demo_plan
from uav_twin.missions.dialects import ARDUPILOT, PX4, dialect_for, uav_mission
from uav_twin.missions.dialects.base import NO_OVERHEAD
from uav_twin.missions.items import (
    HOME,
    MAV_CMD_NAV_DELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    WAIT,
    enu_to_latlon_e7,
    f32,
    home_xy,
    item_from_dict,
    latlon_e7_to_enu,
    level_of_alt,
    uav_legs,
)
from uav_twin.missions.window import window_start_s
from uav_twin.twin.model.errors import UavTwinError

SCHED = [
    [1, 0, 0],  # h0: uav0 takes off to serve
    [1, 1, 2],  # h1: uav0 keeps serving, uav1 serves, uav2 charges
    [0, 1, 1],  # h2: uav0 lands, uav2 goes charge -> serve
    [1, 2, 0],  # h3: uav0 takes off again, uav1 serve -> charge, uav2 lands
]


@pytest.fixture(scope="module")
def plan():
    return demo_plan(SCHED, spread_m=120.0)


def _flown(items):
    return [it for it in items if it.kind != HOME]


def _cmds(items):
    return [it.command for it in _flown(items)]


@pytest.mark.parametrize("d", [PX4, ARDUPILOT], ids=lambda d: d.name)
def test_every_position_is_relative_alt_int_and_the_first_flown_item_is_current(plan, d):
    for uav in range(plan.n_uavs):
        items = uav_mission(plan, uav, d)
        assert [it.seq for it in items] == list(range(len(items)))
        assert (items[0].kind == HOME) == d.home_slot
        flown = _flown(items)
        assert flown[0].current == 1 and all(it.current == 0 for it in items if it is not flown[0])
        for it in flown:
            if it.kind != WAIT or it.command == MAV_CMD_NAV_LOITER_TIME:
                assert it.frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            else:
                assert it.frame == MAV_FRAME_MISSION and (it.x, it.y) == (0, 0)  # no position


def test_px4_waits_count_seconds_and_hold_altitude_in_the_air(plan):
    for uav in range(plan.n_uavs):
        items = _flown(uav_mission(plan, uav, PX4))
        waits = [it for it in items if it.kind == WAIT]
        legs = [g for g in uav_legs(plan, uav) if g.kind == WAIT]
        assert [w.hour for w in waits] == [g.hour for g in legs]
        # on the ground a NAV_DELAY (the only frame PX4 takes it in), in the air NAV_LOITER_TIME (holds)
        want = [MAV_CMD_NAV_LOITER_TIME if g.air else MAV_CMD_NAV_DELAY for g in legs]
        assert [w.command for w in waits] == want
        for w in waits:  # from the previous item's expected end (the day's start) to the hour
            k = items.index(w)
            before = items[k - 1].expect_s if k else 0.0
            assert w.param1 == pytest.approx(w.expect_s - before, abs=0.01)
    air = [it for it in _flown(uav_mission(plan, 1, PX4)) if it.kind == WAIT and it.hour == 3]
    assert air[0].command == MAV_CMD_NAV_LOITER_TIME and air[0].z == plan.scenario.levels.serve


def test_px4_takes_off_again_with_a_waypoint_ardupilot_with_a_takeoff(plan):
    # uav0 lands in hour 2 and serves again in hour 3: a second NAV_TAKEOFF invalidates a PX4 mission
    px4 = [it for it in _flown(uav_mission(plan, 0, PX4)) if it.hour == 3]
    ap = [it for it in _flown(uav_mission(plan, 0, ARDUPILOT)) if it.hour == 3]
    assert _cmds(px4) == [MAV_CMD_NAV_DELAY, MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_WAYPOINT]
    assert _cmds(ap) == [MAV_CMD_NAV_DELAY, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT]
    assert sum(it.command == MAV_CMD_NAV_TAKEOFF for it in uav_mission(plan, 0, PX4)) == 1


def test_ardupilot_waits_for_the_time_of_day_on_its_clock(plan):
    """The plan's hours are the site's local hours; ArduCopter's clock is UTC: a wait for hour h waits
    for h:00 local time as a UTC time of day (Oxford, Ohio in June: EDT, UTC-4)."""
    items = uav_mission(plan, 0, ARDUPILOT)
    waits = [it for it in items if it.kind == WAIT]
    hours = [g.hour for g in uav_legs(plan, 0) if g.kind == WAIT]
    site = plan.scenario.site
    zone = dt.datetime.fromisoformat(site.date).replace(tzinfo=ZoneInfo(site.timezone))
    utc_h = -zone.utcoffset().total_seconds() / 3600.0
    assert plan.scenario.site.timezone == "America/New_York" and utc_h == 4.0
    assert [(w.param1, w.param2, w.param3, w.param4) for w in waits] == [
        (-1.0, float((h + utc_h) % 24), 0.0, 0.0) for h in hours
    ]
    assert all(w.command == MAV_CMD_NAV_DELAY for w in waits)  # in the air too: ArduCopter holds
    shifted = [it for it in uav_mission(plan, 0, ARDUPILOT, utc_offset_s=5 * 3600 + 61) if it.kind == WAIT]
    last = (shifted[-1].param2, shifted[-1].param3, shifted[-1].param4)
    assert last == ((hours[-1] + utc_h + 5.0) % 24, 1.0, 1.0)


def test_waits_only_at_changing_hours(plan):
    for uav in range(plan.n_uavs):
        hours = [g.hour for g in uav_legs(plan, uav) if g.kind == WAIT]
        prev, prev_pos, want = 0, None, []
        for h in range(plan.n_hours):
            a = plan.schedule[h][uav]
            pos = plan.serving_position(h, uav)
            if a != prev or (a == 1 and pos != prev_pos):
                want.append(h)
            prev, prev_pos = a, pos
        assert hours == want


def test_a_uav_on_the_ground_all_day_has_no_mission():
    p = demo_plan([[1, 0], [1, 0], [1, 0]], spread_m=100.0)
    for d in (PX4, ARDUPILOT):
        assert uav_mission(p, 1, d) == []


def test_serving_moves_land_where_the_uav_is_and_charge_goes_straight_up(plan):
    s = plan.scenario
    items = _flown(uav_mission(plan, 0, PX4))
    assert items[1].command == MAV_CMD_NAV_TAKEOFF and items[1].z == s.levels.serve
    hx, hy = home_xy(s, 0)
    assert latlon_e7_to_enu(items[1].x, items[1].y, plan.origin) == pytest.approx((hx, hy), abs=0.02)
    assert latlon_e7_to_enu(items[2].x, items[2].y, plan.origin) == pytest.approx(
        plan.serving_position(0, 0), abs=0.02
    )
    land = [k for k, it in enumerate(items) if it.command == MAV_CMD_NAV_LAND]
    assert len(land) == 1 and items[land[0]].hour == 2
    last = next(it for it in reversed(items[: land[0]]) if it.kind != WAIT)  # where the UAV was
    assert (items[land[0]].x, items[land[0]].y) == (last.x, last.y)
    up = next(it for it in _flown(uav_mission(plan, 1, PX4)) if it.hour == 3 and it.kind != WAIT)
    assert up.command == MAV_CMD_NAV_WAYPOINT and up.z == s.levels.charge


def test_expected_times_follow_the_energy_model(plan):
    s = plan.scenario
    items = _flown(uav_mission(plan, 0, ARDUPILOT))
    extra = ARDUPILOT.extra_s  # what ArduCopter takes beyond distance / speed
    assert items[1].expect_s == pytest.approx(s.levels.serve / s.airframe.v_up + extra("takeoff"))
    p0 = plan.serving_position(0, 0)
    hx, hy = home_xy(s, 0)
    assert items[2].expect_s == pytest.approx(
        items[1].expect_s + math.hypot(p0[0] - hx, p0[1] - hy) / s.airframe.v_lv + extra("goto")
    )
    # the same items without the autopilot's overheads: the plan's times
    bare = _flown(uav_mission(plan, 0, dataclasses.replace(ARDUPILOT, timing=NO_OVERHEAD)))
    assert bare[1].expect_s == pytest.approx(s.levels.serve / s.airframe.v_up)
    assert [it.command for it in bare] == [it.command for it in items]


def test_a_window_starts_from_the_plans_state_then():
    s_plan = demo_plan([[2, 1], [2, 1], [0, 1]], spread_m=60.0)
    s = s_plan.scenario
    start = 3600.0 - 1000.0
    items = _flown(uav_mission(s_plan, 0, PX4, first_hour=1, start_s=start))
    # uav0 charges at 01:00: it takes off to the charging level first, at once, then waits
    assert items[0].command == MAV_CMD_NAV_TAKEOFF and items[0].z == s.levels.charge and items[0].hour == 0
    t_up = start + s.levels.charge / s.airframe.v_up
    assert items[0].expect_s == pytest.approx(t_up + PX4.extra_s("takeoff"))
    wait = items[1]
    assert wait.kind == WAIT and wait.command == MAV_CMD_NAV_LOITER_TIME and wait.hour == 2
    assert wait.param1 == pytest.approx(2 * 3600.0 - items[0].expect_s)  # from the take-off's expected end
    assert all(it.hour >= 0 for it in items)
    legs = uav_legs(s_plan, 1, 1, start_s=start)  # uav1 serves at 01:00: take-off, then its position
    assert [g.kind for g in legs[:2]] == ["takeoff", "goto"] and legs[0].hour == 0


def test_read_back_compares_by_meaning():
    plan = demo_plan([[1], [0]], spread_m=50.0)
    sent = uav_mission(plan, 0, ARDUPILOT)
    got = [dataclasses.replace(sent[0], x=sent[0].x + 7, z=584.09)]  # the vehicle's home in seq 0
    for it in sent[1:]:
        frame = 0 if it.frame == MAV_FRAME_MISSION else 3  # ArduCopter's read-back frames
        p4 = 1.0 if it.command == MAV_CMD_NAV_LAND else it.param4  # ArduCopter's NAV_LAND p4
        got.append(dataclasses.replace(it, frame=frame, current=0, param4=p4))
    assert ARDUPILOT.first_difference(sent, got) is None
    assert PX4.first_difference(sent, got) is not None  # PX4 reads back what was sent
    moved = list(got)
    moved[2] = dataclasses.replace(moved[2], z=moved[2].z + 1.0)
    assert "item 2" in ARDUPILOT.first_difference(sent, moved)
    nan = [dataclasses.replace(sent[1], param4=math.nan)]
    assert ARDUPILOT.same_item(nan[0], dataclasses.replace(sent[1], param4=0.0))  # NaN reads back as 0
    assert "items" in ARDUPILOT.first_difference(sent, got[:-1])
    assert PX4.first_difference(uav_mission(plan, 0, PX4), uav_mission(plan, 0, PX4)) is None


def test_items_round_trip_through_the_log_header(plan):
    for d in (PX4, ARDUPILOT):
        items = uav_mission(plan, 1, d)
        back = [item_from_dict(it.to_dict()) for it in items]
        assert [it.key() for it in back] == [it.key() for it in items]
        assert [(it.kind, it.hour, it.action) for it in back] == [
            (it.kind, it.hour, it.action) for it in items
        ]


def test_an_autopilot_uav_twin_cannot_fly_is_one_line():
    assert dialect_for(12) is PX4 and dialect_for(3) is ARDUPILOT
    with pytest.raises(
        UavTwinError, match="autopilot is MAV_AUTOPILOT_GENERIC: uav-twin flies PX4 and ArduPilot"
    ):
        dialect_for(0, "vehicle 0")


def test_latlon_is_pymap3d_enu():
    origin = (39.507, -84.7452, 290.0)
    lat, lon = enu_to_latlon_e7(1000.0, -500.0, origin)
    want = pymap3d.enu2geodetic(1000.0, -500.0, 0.0, *origin)
    assert lat == round(want[0] * 1e7) and lon == round(want[1] * 1e7)
    assert latlon_e7_to_enu(lat, lon, origin) == pytest.approx((1000.0, -500.0), abs=0.02)


def test_key_is_float32_exact():
    for it in uav_mission(demo_plan([[1]]), 0, PX4):
        k = it.key()
        assert k[4:8] == tuple(f32(v) for v in (it.param1, it.param2, it.param3, it.param4))
        assert f32(k[10]) == k[10]


def test_level_of_alt():
    s = demo_plan([[0]]).scenario
    assert level_of_alt(s, 0.3) == 0
    assert level_of_alt(s, 299.0) == 1
    assert level_of_alt(s, 1400.0) == 2
    assert level_of_alt(s, 800.0) == -1


def test_a_window_leads_by_the_bring_up_allowed():
    plan = demo_plan([[2, 1], [2, 1], [0, 1]], spread_m=60.0)
    base = window_start_s(plan, 1, "ardupilot", 10.0)
    late = window_start_s(plan, 1, "ardupilot", 10.0, bringup_wall_s=60.0)
    assert late == pytest.approx(base - 52.0 * 10.0)
    assert window_start_s(plan, 0, "ardupilot", 10.0, bringup_wall_s=60.0) == 0.0  # a day: at once
