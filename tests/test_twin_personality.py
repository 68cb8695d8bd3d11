"""The twin's two personalities (twin/emulator/personality.py) without a SITL build: what PX4 and ArduPilot do
differently, on the vehicle and over MAVLink (tests/conformance compares each with the real one)."""

from __future__ import annotations

import math
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from support import DAY_PARAMS, Gcs, free_base_port
from uav_twin.missions.twinproc import FleetProcess
from uav_twin.twin.emulator.fleet import FleetEmulator
from uav_twin.twin.emulator.mission import utc_wait_s
from uav_twin.twin.emulator.personality import ARDUPILOT, PX4, personality
from uav_twin.twin.emulator.vehicle import (
    MS_ACTIVE,
    MS_COMPLETE,
    MS_NO_MISSION,
    NAV_DELAY,
    NAV_LAND,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    MissionItem,
    Vehicle,
)
from uav_twin.twin.model import physics as ph
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import Scenario

M = mavlink
REL = 6


def item(seq: int, cmd: int, z: float = 0.0, p1: float = 0.0, frame: int = REL) -> MissionItem:
    return MissionItem(seq, frame, cmd, 0, 1, p1, -1, -1, -1, 0, 0, z, rel_alt=z)


def reached(v: Vehicle) -> list[int]:
    return [e[1] for e in v.outbox if e[0] == "reached"]


def texts(v: Vehicle) -> list[str]:
    return [e[2] for e in v.outbox if e[0] == "text"]


# ----------------------------------------------------------------------------- PX4
def test_px4_mission_start_arms_preflight_disarm_ends_a_ground_wait() -> None:
    v = Vehicle(Scenario(), 0)
    v.set_mission([item(0, NAV_DELAY, p1=60.0, frame=2), item(1, NAV_TAKEOFF, 10.0), item(2, NAV_LAND)])
    assert v.start_mission(0) == 0 and v.armed and v.mode == "AUTO.MISSION"
    v.advance(9.9)
    assert v.armed
    v.advance(10.1)  # COM_DISARM_PRFLT = 10 s, never took off
    assert not v.armed and "Disarmed by auto preflight disarming" in texts(v)
    v.advance(120.0)
    assert v.current == 1 and v.alt == 0.0 and v.mode == "AUTO.MISSION"  # the take-off waits, disarmed
    assert v.arm(True) == 0  # armed again: the mission goes on
    v.advance(121.0)
    assert v.alt == pytest.approx(4.0)


def test_px4_landing_inside_the_mission_does_not_disarm_final_one_does() -> None:
    s = Scenario()
    for land_s, armed_after in ((2.0, False), (-1.0, True)):
        v = Vehicle(s, 0, params={"COM_DISARM_LAND": land_s})
        v.set_mission(
            [
                item(0, NAV_TAKEOFF, 8.0),
                item(1, NAV_LAND),
                item(2, NAV_DELAY, p1=5.0, frame=2),
                item(3, NAV_WAYPOINT, 8.0),
                item(4, NAV_LAND),
            ]
        )
        v.start_mission(0)
        v.advance(2.0 + 2.0 + v.timing.land_complete_s + 2.5)  # up, down, landed, into the delay
        assert v.alt == 0.0 and v.armed and v.current == 2
        v.advance(60.0)
        assert reached(v) == [0, 1, 2, 3, 4] and v.mission_state == MS_COMPLETE
        assert v.armed is armed_after


def test_px4_second_takeoff_is_an_invalid_mission() -> None:
    v = Vehicle(Scenario(), 0)
    v.set_mission(
        [item(0, NAV_TAKEOFF, 8.0), item(1, NAV_LAND), item(2, NAV_TAKEOFF, 8.0), item(3, NAV_LAND)]
    )
    assert not v.mission_valid and v.mission_state == MS_NO_MISSION
    assert v.start_mission(0) == 2 and not v.armed
    assert "Mission start denied! No valid mission" in texts(v)
    v.set_mission(
        [item(0, NAV_TAKEOFF, 8.0), item(1, NAV_LAND), item(2, NAV_WAYPOINT, 8.0), item(3, NAV_LAND)]
    )
    assert v.mission_valid and v.start_mission(0) == 0


def test_px4_airborne_delay_sinks_and_time_of_day_is_at_once() -> None:
    s = Scenario()
    v = Vehicle(s, 0, params={"MPC_Z_V_AUTO_DN": 1.5})
    delay_tod = MissionItem(1, 2, NAV_DELAY, 0, 1, -1, 23, 59, 0, 0, 0, 0.0)
    v.set_mission(
        [item(0, NAV_TAKEOFF, 20.0), delay_tod, item(2, NAV_DELAY, p1=4.0, frame=2), item(3, NAV_LAND)]
    )
    v.start_mission(0)
    v.advance(5.1)  # 20 m at 4 m/s: the time of day went by at once
    assert v.current == 2 and v.alt == pytest.approx(20.0 - 0.1 * 1.5)  # sinking since 5.0 s
    v.advance(9.0)
    assert v.alt == pytest.approx(20.0 - 4 * 1.5) and v.armed
    v.advance(9.01)
    assert v.current == 3


def test_px4_speed_parameters_fly_and_clamp() -> None:
    s = Scenario()
    v = Vehicle(s, 0, params={"MPC_Z_VEL_MAX_UP": 3.0})
    assert v.v_up == 3.0  # clamped with its limit
    changes = v.set_param("MPC_Z_V_AUTO_UP", 2.0)
    assert changes == [("MPC_Z_V_AUTO_UP", 2.0, "")] and v.v_up == 2.0
    v.set_mission([item(0, NAV_TAKEOFF, 20.0)])
    v.start_mission(0)
    v.advance(10.0)
    assert v.alt == pytest.approx(20.0) and v.used_wh == pytest.approx(
        float(ph.total_power(s, 0, 2.0)) * 10 / 3600
    )
    out = v.set_param("MPC_Z_V_AUTO_UP", 5.0)
    assert out[0] == ("MPC_Z_V_AUTO_UP", 5.0, "") and out[1][:2] == ("MPC_Z_V_AUTO_UP", 3.0)
    assert "Ascent speed has been constrained by max speed" in texts(v) and v.v_up == 3.0


def test_scenario_speeds_are_the_defaults() -> None:
    s = Scenario()
    for p in (PX4, ARDUPILOT):
        v = Vehicle(s, 0, autopilot=p)
        af = s.airframe
        assert (v.v_up, v.v_dn, v.v_lv, v.v_land) == (af.v_up, af.v_dn, af.v_lv, af.v_dn)
    ap = Vehicle(s, 0, autopilot="ardupilot")
    assert ap.params.get("WPNAV_SPEED_UP") == af.v_up * 100 and ap.params.get("DISARM_DELAY") == 10


# ----------------------------------------------------------------------------- ArduPilot
def _ap(**params: float) -> Vehicle:
    v = Vehicle(Scenario(), 0, autopilot="ardupilot", params=params)
    return v


def _home() -> MissionItem:
    return item(0, NAV_WAYPOINT)


def test_ardupilot_start_sequence() -> None:
    v = _ap()
    v.set_mission([_home(), item(1, NAV_TAKEOFF, 10.0), item(2, NAV_LAND)])
    assert v.mission_start(1, 2) == 2 and v.mode == "STABILIZE"  # first / last item: DENIED
    assert v.mission_start(0, 0) == 0 and v.mode == "AUTO" and not v.armed and v.current == 1
    assert v.arm(True) == 4 and "Arm: AUTO mode not armable" in texts(v)
    assert v.set_mode("GUIDED") == 0 and v.arm(True) == 0
    assert v.mission_start(0, 0) == 0 and v.mode == "AUTO"
    v.advance(1.0)
    assert v.alt > 0.0


def test_ardupilot_ground_disarm_delay_restarts_the_mission() -> None:
    v = _ap(DISARM_DELAY=5)
    v.set_mission([_home(), item(1, NAV_DELAY, p1=30.0, frame=2), item(2, NAV_TAKEOFF, 10.0)])
    v.set_mode("GUIDED")
    v.arm(True)
    v.mission_start(0, 0)
    v.advance(5.1)
    assert not v.armed and v.current == 1 and v.mode == "AUTO" and v.mission_state == MS_ACTIVE
    v.advance(34.9)
    assert v.current == 1
    v.advance(35.2)  # the delay began again at the disarm
    assert v.current == 2 and v.alt == 0.0 and reached(v) == [1]


@pytest.mark.parametrize(("options", "want"), [(4, [1, 2, 3, 4]), (0, [1])])
def test_ardupilot_landing_goes_on_only_with_continue_after_land(options: int, want: list[int]) -> None:
    v = _ap(DISARM_DELAY=0, MIS_OPTIONS=options)
    v.set_mission(
        [
            _home(),
            item(1, NAV_TAKEOFF, 8.0),
            item(2, NAV_LAND),
            item(3, NAV_DELAY, p1=5.0, frame=2),
            item(4, NAV_TAKEOFF, 8.0),
            item(5, NAV_LAND),
        ]
    )
    v.set_mode("GUIDED")
    v.arm(True)
    v.mission_start(0, 0)
    v.advance(200.0)
    assert reached(v) == want and not v.armed  # no MISSION_ITEM_REACHED for the NAV_LAND that ends it
    assert v.current in (1, 2) and v.mode == "AUTO"  # back at item 1 (a take-off that waits)


def test_ardupilot_utc_wait_is_arducopter_s() -> None:
    t = 5 * 3600 + 5 * 60 + 14.86  # 05:05:14.86
    assert utc_wait_s(t, 5, -1, -1) == pytest.approx(86400 - 375.86, abs=1e-6)  # passed: next day
    assert utc_wait_s(t, -1, 6, 0) == pytest.approx(45.14, abs=1e-6)  # next xx:06:00
    assert utc_wait_s(t, -1, -1, 15) == pytest.approx(0.14, abs=1e-6)  # next xx:xx:15
    assert utc_wait_s(t, -1, -1, 10) == pytest.approx(55.14, abs=1e-6)  # passed: next minute
    assert utc_wait_s(t, 5, 6, 0) == pytest.approx(45.14, abs=1e-6)
    assert utc_wait_s(t, -1, -1, -1) == pytest.approx(0.14, abs=1e-6)  # the next whole second


# ----------------------------------------------------------------------------- over MAVLink
def _int32(v: int) -> float:
    return struct.unpack("<f", struct.pack("<i", v))[0]


def test_identity_and_telemetry_over_mavlink() -> None:
    base = free_base_port(1)
    for p in (PX4, ARDUPILOT):
        with (
            Gcs(base) as gcs,
            FleetEmulator(Scenario(), n_uavs=1, base_port=base, speed=50.0, autopilot=p.name) as f,
        ):
            first = gcs.wait_heartbeat(3.0)
            hb = gcs.wait_heartbeat(3.0)
            assert hb.autopilot == p.autopilot and hb.type == M.MAV_TYPE_QUADROTOR
            assert hb.custom_mode == p.modes[p.boot_mode].custom_mode
            assert first.system_status == (p.boot_status or M.MAV_STATE_STANDBY) and hb.system_status == 3
            assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
            av = gcs.recv_type("AUTOPILOT_VERSION")
            # FTP claimed only where the parameter file is served (ArduPilot's @PARAM/param.pck)
            assert bool(av.capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP) == p.ftp_params
            assert (
                gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_RAW_INT) == 0
            )  # sent when asked
            gps = gcs.recv_type("GPS_RAW_INT", 5.0)
            assert gps.fix_type == p.gps_fix >= 3
            st = gcs.recv_type("SYS_STATUS", 5.0)
            fence = M.MAV_SYS_STATUS_GEOFENCE
            assert st.onboard_control_sensors_health & (M.MAV_SYS_STATUS_PREARM_CHECK | fence)
            assert st.onboard_control_sensors_present & st.onboard_control_sensors_enabled == (
                st.onboard_control_sensors_present
            )
            utc = gcs.recv_type("SYSTEM_TIME", 5.0)
            if p.host_utc:
                assert abs(utc.time_unix_usec / 1e6 - time.time()) < 2.0
            else:
                epoch = f.clock.epoch_unix  # the simulated day's 00:00 + simulated time
                assert utc.time_unix_usec / 1e6 == pytest.approx(epoch + utc.time_boot_ms / 1e3, abs=1e-3)


def test_mission_protocol_over_mavlink() -> None:
    base = free_base_port(1)
    with Gcs(base) as gcs, FleetEmulator(Scenario(), n_uavs=1, base_port=base, speed=None, start_paused=True):
        gcs.wait_heartbeat(3.0)
        ok = [(NAV_TAKEOFF, REL, 0, 0, 0, math.nan, 0, 0, 10.0), (NAV_LAND, REL, 0, 0, 0, 0, 0, 0, 0.0)]
        assert gcs.upload(ok) == M.MAV_MISSION_ACCEPTED
        bad = [ok[0], (NAV_DELAY, REL, 5, -1, -1, -1, 0, 0, 0.0), ok[1]]
        assert gcs.upload(bad) == M.MAV_MISSION_UNSUPPORTED  # PX4: NAV_DELAY only in frame MISSION
        gcs.send(M.MAVLink_mission_request_list_message(1, 1, 0))
        assert gcs.recv_type("MISSION_COUNT").count == 2  # the old mission is kept
        assert gcs.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 1) == M.MAV_RESULT_UNSUPPORTED
        gcs.send(M.MAVLink_mission_set_current_message(1, 1, 1))
        assert gcs.recv_type("MISSION_CURRENT").seq == 1


def test_ardupilot_parameters_over_mavlink() -> None:
    base = free_base_port(1)
    with (
        Gcs(base) as gcs,
        FleetEmulator(
            Scenario(), n_uavs=1, base_port=base, speed=None, start_paused=True, autopilot="ardupilot"
        ),
    ):
        gcs.wait_heartbeat(3.0)
        for value, want in ((2.7, 2.0), (300.0, 127.0), (-3.0, -3.0)):
            gcs.send(M.MAVLink_param_set_message(1, 1, b"DISARM_DELAY", value, M.MAV_PARAM_TYPE_REAL32))
            pv = gcs.recv_type("PARAM_VALUE")
            assert (pv.param_id, pv.param_value, pv.param_type) == (
                "DISARM_DELAY",
                want,
                M.MAV_PARAM_TYPE_INT8,
            )
        gcs.send(M.MAVLink_param_request_read_message(1, 1, b"MIS_OPTIONS", -1))
        pv = gcs.recv_type("PARAM_VALUE")
        assert (pv.param_value, pv.param_type, pv.param_index) == (0.0, M.MAV_PARAM_TYPE_INT16, 65535)
        gcs.send(M.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32))
        with pytest.raises(TimeoutError):
            gcs.recv(lambda m: m.get_type() in ("PARAM_VALUE", "STATUSTEXT"), 0.5)


def test_px4_integer_parameters_travel_bytewise() -> None:
    base = free_base_port(1)
    with Gcs(base) as gcs, FleetEmulator(Scenario(), n_uavs=1, base_port=base, speed=None, start_paused=True):
        gcs.wait_heartbeat(3.0)
        gcs.send(M.MAVLink_param_set_message(1, 1, b"NAV_DLL_ACT", _int32(2), M.MAV_PARAM_TYPE_INT32))
        pv = gcs.recv_type("PARAM_VALUE")
        assert pv.param_type == M.MAV_PARAM_TYPE_INT32 and pv.param_value == _int32(2)
        gcs.send(M.MAVLink_param_set_message(1, 1, b"NAV_DLL_ACT", 0.0, M.MAV_PARAM_TYPE_REAL32))
        with pytest.raises(TimeoutError):  # an INT32 sent as REAL32: no answer
            gcs.recv_type("PARAM_VALUE", 0.5)


def test_a_later_start_with_given_batteries() -> None:
    s = Scenario()
    base = free_base_port(2)
    t0 = 10.5 * 3600.0
    with FleetEmulator(
        s, n_uavs=2, base_port=base, speed=None, start_paused=True, t0_s=t0, initial_wh=[300, 450]
    ) as f:
        assert f.clock.now() == t0 and [v.battery_wh for v in f.vehicles] == [300.0, 450.0]
        assert all(v.t == t0 for v in f.vehicles)
    for bad in ({"t0_s": -1.0}, {"initial_wh": [1.0]}, {"initial_wh": 1e6}, {"params": {"NOPE": 1}}):
        with pytest.raises(UavTwinError):
            FleetEmulator(s, n_uavs=2, base_port=base, **bad)
    with pytest.raises(UavTwinError):
        personality("apm")


def test_the_twin_process_takes_the_autopilot_and_start() -> None:
    base = free_base_port(1)
    with Gcs(base) as gcs:
        proc = FleetProcess(Scenario(), 1, base, None, autopilot="ardupilot", t0_s=7200.0, initial_wh=[321.0])
        try:
            assert proc.clock.now() == 7200.0
            hb = gcs.wait_heartbeat(10.0)
            assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
            named = gcs.recv(lambda m: m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "BATT_WH", 10.0)
            assert named.value == pytest.approx(321.0) and named.time_boot_ms == 7_200_000
        finally:
            proc.stop()


def test_hourly_samples_on_both_personalities() -> None:
    for p in ("px4", "ardupilot"):
        base = free_base_port(1)
        with (
            Gcs(base) as gcs,
            FleetEmulator(
                Scenario(),
                n_uavs=1,
                base_port=base,
                speed=None,
                start_paused=True,
                autopilot=p,
                params=DAY_PARAMS if p == "px4" else {},
            ) as f,
        ):
            gcs.wait_heartbeat(3.0)
            f.clock.set_limit(3.5 * 3600.0)
            f.clock.resume()
            hours: set[int] = set()
            want = {3_600_000, 7_200_000, 10_800_000}
            deadline = time.monotonic() + 10.0
            while not want <= hours and time.monotonic() < deadline:
                for m in gcs.poll():
                    if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "E_USED":
                        hours.add(m.time_boot_ms)
            assert want <= hours


def test_ardupilot_start_on_the_ground_needs_a_takeoff_next() -> None:
    v = _ap(DISARM_DELAY=0)
    v.set_mission(
        [_home(), item(1, NAV_DELAY, p1=5.0, frame=2), item(2, NAV_TAKEOFF, 8.0), item(3, NAV_WAYPOINT, 8.0)]
    )
    v.set_mode("GUIDED")
    v.arm(True)
    assert v.set_current(3) == 0 and v.mission_start(0, 0) == 4  # a waypoint first: FAILED
    assert "Auto: Missing Takeoff Cmd" in texts(v) and v.mode == "GUIDED"
    assert v.set_current(1) == 0 and v.mission_start(0, 0) == 0  # a NAV_DELAY, then the take-off


def _climb_to(gcs: Gcs, alt_m: float, timeout: float = 30.0) -> float:
    """The relative altitude (m) once GLOBAL_POSITION_INT shows ``alt_m`` reached (or the last seen)."""
    end, rel = time.monotonic() + timeout, -1.0
    while time.monotonic() < end and abs(rel - alt_m) > 0.2:
        rel = gcs.recv_type("GLOBAL_POSITION_INT", 5.0).relative_alt / 1000.0
    return rel


def test_hand_takeoff_climbs_where_the_autopilot_would() -> None:
    """COMMAND_LONG NAV_TAKEOFF as a ground station sends it (MAVProxy's ``takeoff 20``): ArduCopter
    climbs to param7 m above home (in GUIDED), PX4 to param7 m AMSL; RTL brings either home."""
    base = free_base_port(1)
    s = Scenario()
    for p, param7 in ((ARDUPILOT, 20.0), (PX4, s.site.origin_alt + 20.0)):
        with (
            Gcs(base) as gcs,
            FleetEmulator(s, n_uavs=1, base_port=base, speed=10.0, autopilot=p.name),
        ):
            gcs.wait_heartbeat(3.0)
            if p is ARDUPILOT:
                guided = p.modes["GUIDED"].custom_mode
                assert gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, guided) == 0
            assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, param7) == 0
            assert _climb_to(gcs, 20.0) == pytest.approx(20.0, abs=0.2), p.name
            assert gcs.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == 0
            assert _climb_to(gcs, 0.0, timeout=60.0) == pytest.approx(0.0, abs=0.2), p.name
