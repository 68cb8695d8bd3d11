"""Plan -> MISSION_ITEM_INT missions (missions.items)."""

from __future__ import annotations

import math

import pymap3d
import pytest

from uav_twin.missions.demo import demo_plan
from uav_twin.missions.items import (
    MAV_CMD_NAV_DELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    enu_to_latlon_e7,
    f32,
    home_xy,
    latlon_e7_to_enu,
    level_of_alt,
    plan_missions,
    uav_mission,
)

SCHED = [
    [1, 0, 0],  # h0: uav0 takes off to serve
    [1, 1, 2],  # h1: uav0 keeps serving (moves? depends on waypoints), uav1 serves, uav2 charges
    [0, 1, 1],  # h2: uav0 lands, uav2 goes charge -> serve
    [0, 2, 0],  # h3: uav1 serve -> charge, uav2 lands
]


@pytest.fixture(scope="module")
def plan():
    return demo_plan(SCHED, spread_m=120.0)


def _cmds(items):
    return [it.command for it in items]


def test_every_item_is_global_relative_alt_int_and_first_is_current(plan):
    for items in plan_missions(plan):
        assert items[0].current == 1
        assert all(it.current == 0 for it in items[1:])
        assert [it.seq for it in items] == list(range(len(items)))
        for it in items:
            assert it.frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            assert it.autocontinue == 1
            assert it.mission_type == 0


def test_uav0_serve_then_land(plan):
    items = uav_mission(plan, 0)
    s = plan.scenario
    # hour 0: delay, takeoff to serving level at home, waypoint to P2 at serving level
    assert items[0].command == MAV_CMD_NAV_DELAY
    assert (items[0].param1, items[0].param2, items[0].param3, items[0].param4) == (-1.0, 0.0, 0.0, 0.0)
    assert items[1].command == MAV_CMD_NAV_TAKEOFF and items[1].z == s.levels.serve
    hx, hy = home_xy(s, 0)
    assert latlon_e7_to_enu(items[1].x, items[1].y, plan.origin) == pytest.approx((hx, hy), abs=0.02)
    assert items[2].command == MAV_CMD_NAV_WAYPOINT and items[2].z == s.levels.serve
    p0 = plan.serving_position(0, 0)
    assert latlon_e7_to_enu(items[2].x, items[2].y, plan.origin) == pytest.approx(p0, abs=0.02)
    # the land hour lands where the UAV is
    land = [it for it in items if it.command == MAV_CMD_NAV_LAND]
    assert len(land) == 1 and land[0].hour == 2 and land[0].z == 0.0
    before = items[land[0].seq - 2]  # the waypoint before the hour-2 delay
    assert (land[0].x, land[0].y) == (before.x, before.y)


def test_delays_only_at_changing_hours(plan):
    for uav in range(plan.n_uavs):
        items = uav_mission(plan, uav)
        delay_hours = [int(it.param2) for it in items if it.command == MAV_CMD_NAV_DELAY]
        prev, prev_pos, want = 0, None, []
        for h in range(plan.n_hours):
            a = plan.schedule[h][uav]
            pos = plan.serving_position(h, uav)
            if a != prev or (a == 1 and pos != prev_pos):
                want.append(h)
            prev, prev_pos = a, pos
        assert delay_hours == want


def test_hours_that_keep_action_and_position_add_nothing():
    plan = demo_plan([[1, 0], [1, 0], [1, 0]], spread_m=100.0)
    # same P2 point every hour for m = 1? make it so by construction: force equal waypoints
    items = uav_mission(plan, 1)
    assert items == []  # uav1 stays on the ground all day: empty mission
    ground_then_charge = uav_mission(demo_plan([[0], [2], [2], [0]]), 0)
    assert _cmds(ground_then_charge) == [
        MAV_CMD_NAV_DELAY,
        MAV_CMD_NAV_TAKEOFF,
        MAV_CMD_NAV_DELAY,
        MAV_CMD_NAV_LAND,
    ]
    assert ground_then_charge[1].z == 1400.0
    assert [int(it.param2) for it in ground_then_charge if it.command == MAV_CMD_NAV_DELAY] == [1, 3]


def test_charge_from_serve_goes_straight_up(plan):
    items = uav_mission(plan, 1)
    i = next(k for k, it in enumerate(items) if it.hour == 3 and it.command != MAV_CMD_NAV_DELAY)
    up = items[i]
    assert up.command == MAV_CMD_NAV_WAYPOINT and up.z == plan.scenario.levels.charge
    prev_wp = [it for it in items[:i] if it.command == MAV_CMD_NAV_WAYPOINT][-1]
    assert (up.x, up.y) == (prev_wp.x, prev_wp.y)


def test_serve_from_charge_is_a_waypoint_not_a_takeoff(plan):
    items = uav_mission(plan, 2)
    h2 = [it for it in items if it.hour == 2]
    assert _cmds(h2) == [MAV_CMD_NAV_DELAY, MAV_CMD_NAV_WAYPOINT]
    assert h2[1].z == plan.scenario.levels.serve


def test_expected_times_follow_the_energy_model(plan):
    s = plan.scenario
    items = uav_mission(plan, 0)
    assert items[1].expect_s == pytest.approx(s.levels.serve / s.airframe.v_up)
    p0 = plan.serving_position(0, 0)
    hx, hy = home_xy(s, 0)
    assert items[2].expect_s == pytest.approx(
        items[1].expect_s + math.hypot(p0[0] - hx, p0[1] - hy) / s.airframe.v_lv
    )


def test_latlon_is_pymap3d_enu():
    origin = (39.507, -84.7452, 290.0)
    lat, lon = enu_to_latlon_e7(1000.0, -500.0, origin)
    want = pymap3d.enu2geodetic(1000.0, -500.0, 0.0, *origin)
    assert lat == round(want[0] * 1e7) and lon == round(want[1] * 1e7)
    assert latlon_e7_to_enu(lat, lon, origin) == pytest.approx((1000.0, -500.0), abs=0.02)


def test_key_is_float32_exact():
    items = uav_mission(demo_plan([[1]]), 0)
    for it in items:
        k = it.key()
        assert k[4:8] == tuple(f32(v) for v in (it.param1, it.param2, it.param3, it.param4))
        assert f32(k[10]) == k[10]


def test_level_of_alt():
    s = demo_plan([[0]]).scenario
    assert level_of_alt(s, 0.3) == 0
    assert level_of_alt(s, 299.0) == 1
    assert level_of_alt(s, 1400.0) == 2
    assert level_of_alt(s, 800.0) == -1
