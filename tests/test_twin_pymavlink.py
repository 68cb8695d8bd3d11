"""pymavlink against the running fleet over real loopback UDP: a charging mission, energy per
phase equal to twin.model.physics, the mission/command/parameter protocols and their errors."""

from __future__ import annotations

import itertools
import math
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from support import DAY_PARAMS, LINK_LOST_S, free_base_port, paused_fleet, schedule_mission
from uav_twin.twin.emulator.fleet import FleetEmulator
from uav_twin.twin.emulator.mavcodec import px4_custom_mode
from uav_twin.twin.model import physics as ph
from uav_twin.twin.model.scenario import Scenario

M = mavlink


@pytest.fixture
def fleet1():
    with paused_fleet(free_base_port(2), n_uavs=2) as fleet_and_gcs:
        yield fleet_and_gcs


def test_charging_mission_energy_per_phase(fleet1) -> None:
    fleet, gcs = fleet1
    s = fleet.scenario
    items = schedule_mission(s, [0] * 6 + [2] * 8 + [0])  # 06:00 climb, charge to 14:00, land
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    fleet.clock.set_limit(0.0)
    assert gcs.command(M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_ACCEPTED
    batt: dict[float, float] = {}
    modes, landed, reached = set(), [], []
    currents: list[int] = []
    p_noon: list[float] = []
    t_last = 0.0
    deadline = time.monotonic() + 40
    while t_last < 15 * 3600 and time.monotonic() < deadline:
        fleet.clock.set_limit(t_last + 1800.0)  # backpressure: stay close to what we read
        for m in gcs.poll():
            ty = m.get_type()
            if ty == "NAMED_VALUE_FLOAT" and m.name == "BATT_WH":
                batt[m.time_boot_ms / 1000.0] = m.value
                t_last = max(t_last, m.time_boot_ms / 1000.0)
            elif ty == "HEARTBEAT":
                modes.add(m.custom_mode)
            elif ty == "EXTENDED_SYS_STATE":
                landed.append(m.landed_state)
            elif ty == "MISSION_ITEM_REACHED":
                reached.append(m.seq)
            elif ty == "BATTERY_STATUS":
                currents.append(m.current_battery)
            elif ty == "NAMED_VALUE_FLOAT" and m.name == "P_HARV" and m.time_boot_ms == 12 * 3600_000:
                p_noon.append(m.value)
    assert t_last >= 15 * 3600, "mission did not run to 15:00"
    e0 = s.battery.initial_wh
    climb_s = float(ph.transit_time(s, 0, 2))
    t_arr = 6 * 3600 + climb_s
    # phase 1: on the ground until 06:00 - nothing spent
    assert batt[6 * 3600.0] == pytest.approx(e0, abs=0.1)
    # phase 2: the climb
    assert batt[t_arr] == pytest.approx(e0 - float(ph.transit_energy(s, 0, 2)), abs=0.1)
    # phase 3: holding at the charging level, harvesting; battery clipped at capacity
    tab = ph.transition_table(s)
    e = e0
    for h, (a, b) in enumerate([(0, 0)] * 6 + [(0, 2)] + [(2, 2)] * 7 + [(2, 0)]):
        e = float(tab.step(h, a, b, e)[0])
        assert batt[(h + 1) * 3600.0] == pytest.approx(e, abs=0.1), f"hour {h}"
    # phase 4: the descent, then on the ground
    t_down = 14 * 3600 + float(ph.transit_time(s, 2, 0))
    assert batt[t_down] == pytest.approx(batt[14 * 3600.0] - float(ph.transit_energy(s, 2, 0)), abs=0.1)
    assert fleet.vehicles[0].level == 0 and not fleet.vehicles[0].armed
    assert px4_custom_mode("AUTO.MISSION") in modes
    assert {1, 2, 3, 4} <= set(landed)  # on ground, in air, taking off, landing
    assert reached == list(range(len(items)))
    assert min(currents) < 0 < max(currents)  # negative while charging
    assert p_noon == [pytest.approx(float(ph.harvest_power(s, 12.0)))]
    assert fleet.stats()["heartbeat_max_gap_s"] < LINK_LOST_S


def test_mission_protocol_and_errors(fleet1) -> None:
    fleet, gcs = fleet1
    ok = (M.MAV_CMD_NAV_TAKEOFF, 6, 0, 0, 0, 0, int(39.5071e7), int(-84.7452e7), 30.0)
    # unsupported command / frame / bad latitude, each refused with its MISSION_ACK
    assert (
        gcs.upload([ok, (M.MAV_CMD_DO_SET_SERVO, 2, 1, 1500, 0, 0, 0, 0, 0.0)]) == M.MAV_MISSION_UNSUPPORTED
    )
    assert gcs.upload([(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_LOCAL_NED, 0, 0, 0, 0, 1, 1, 5.0)]) == (
        M.MAV_MISSION_UNSUPPORTED_FRAME
    )
    assert gcs.upload([(M.MAV_CMD_NAV_WAYPOINT, 6, 0, 0, 0, 0, int(95e7), 0, 5.0)]) == (
        M.MAV_MISSION_INVALID_PARAM5_X
    )
    assert gcs.upload([(M.MAV_CMD_NAV_DELAY, 2, -1, 25, 0, 0, 0, 0, 0.0)]) == M.MAV_MISSION_INVALID_PARAM2
    assert fleet.vehicles[0].mission == []  # a refused upload leaves the old mission
    # too many items / a mission type no upload can have
    gcs.send(M.MAVLink_mission_count_message(1, 1, 5000, 0))
    assert gcs.recv_type("MISSION_ACK").type == M.MAV_MISSION_NO_SPACE
    gcs.send(M.MAVLink_mission_count_message(1, 1, 3, M.MAV_MISSION_TYPE_ALL))
    assert gcs.recv_type("MISSION_ACK").type == M.MAV_MISSION_UNSUPPORTED
    # an item with no upload in progress
    gcs.send(M.MAVLink_mission_item_int_message(1, 1, 0, 6, 16, 0, 1, 0, 0, 0, 0, 0, 0, 10.0, 0))
    assert gcs.recv_type("MISSION_ACK").type == M.MAV_MISSION_ERROR
    # out-of-order items are re-requested
    gcs.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
    assert gcs.recv_type("MISSION_REQUEST_INT").seq == 0
    gcs.send(M.MAVLink_mission_item_int_message(1, 1, 1, 6, 16, 0, 1, 0, 0, 0, 0, 0, 0, 10.0, 0))
    assert gcs.recv_type("MISSION_REQUEST_INT").seq == 0
    cmd, fr, p1, p2, p3, p4, x, y, z = ok
    gcs.send(M.MAVLink_mission_item_int_message(1, 1, 0, fr, cmd, 0, 1, p1, p2, p3, p4, x, y, z, 0))
    assert gcs.recv_type("MISSION_REQUEST_INT").seq == 1
    # legacy MISSION_ITEM (float degrees, non-INT frame) is accepted too
    gcs.send(
        M.MAVLink_mission_item_message(1, 1, 1, 3, 21, 0, 1, 0, 0, 0, math.nan, 39.5072, -84.7452, 0.0, 0)
    )
    assert gcs.recv_type("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    # download, INT and legacy
    gcs.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    assert gcs.recv_type("MISSION_COUNT").count == 2
    gcs.send(M.MAVLink_mission_request_int_message(1, 1, 0, 0))
    it = gcs.recv_type("MISSION_ITEM_INT")
    assert (it.seq, it.command, it.x, it.y, it.z, it.frame) == (0, cmd, x, y, z, fr)
    gcs.send(M.MAVLink_mission_request_message(1, 1, 1, 0))
    leg = gcs.recv_type("MISSION_ITEM")
    assert leg.command == 21 and leg.x == pytest.approx(39.5072) and leg.frame == 3
    gcs.send(M.MAVLink_mission_request_int_message(1, 1, 7, 0))
    assert gcs.recv_type("MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE
    gcs.send(M.MAVLink_mission_ack_message(1, 1, 0, 0))
    # set current, clear
    gcs.send(M.MAVLink_mission_set_current_message(1, 1, 1))
    assert gcs.recv_type("MISSION_CURRENT").seq == 1
    gcs.send(M.MAVLink_mission_clear_all_message(1, 1, 0))
    assert gcs.recv_type("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert fleet.vehicles[0].mission == []
    # a stalled upload is re-requested, then given up as PX4 does (STATUSTEXT, no MISSION_ACK; the
    # clock is paused, so the timers count wall seconds)
    gcs.send(M.MAVLink_mission_count_message(1, 1, 1, 0))
    seqs = [gcs.recv_type("MISSION_REQUEST_INT").seq for _ in range(3)]
    assert seqs == [0, 0, 0]
    seen: list[str] = []

    def timeout_text(m) -> bool:
        seen.append(m.get_type())
        return m.get_type() == "STATUSTEXT" and m.text == "Operation timeout"

    gcs.recv(timeout_text, 8.0)
    assert "MISSION_ACK" not in seen


def test_commands_params_streams(fleet1) -> None:
    fleet, gcs = fleet1
    assert gcs.command(31337) == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, math.nan, math.nan) == M.MAV_RESULT_DENIED  # NaN: no crash
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    av = gcs.recv_type("AUTOPILOT_VERSION")
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
    home = gcs.recv_type("HOME_POSITION")
    assert home.latitude == pytest.approx(fleet.scenario.site.origin_lat * 1e7, abs=2)
    assert gcs.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_DENIED  # no mission
    # parameters
    gcs.send(M.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1))
    assert gcs.recv_type("PARAM_VALUE").param_value == pytest.approx(2.5)
    gcs.send(M.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 12.0, M.MAV_PARAM_TYPE_REAL32))
    assert gcs.recv_type("PARAM_VALUE").param_value == pytest.approx(12.0)
    gcs.send(M.MAVLink_param_set_message(1, 1, b"TWIN_V_UP", 99.0, M.MAV_PARAM_TYPE_REAL32))
    pv = gcs.recv_type("PARAM_VALUE")
    assert pv.param_id == "TWIN_V_UP" and pv.param_value == pytest.approx(4.0)
    gcs.send(M.MAVLink_param_request_list_message(1, 1))
    names = {gcs.recv_type("PARAM_VALUE").param_id for _ in range(len(fleet.links[0].params.names))}
    assert {"MIS_TAKEOFF_ALT", "TWIN_P_HOVER", "TWIN_CAP_WH"} <= names
    # arm, take off to MIS_TAKEOFF_ALT (param7 NaN, as MAVSDK sends), mode, land
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == M.MAV_RESULT_ACCEPTED
    # stream rate: GLOBAL_POSITION_INT every 1 s simulated
    us = 1_000_000
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, us) == 0
    fleet.clock.resume()
    fleet.clock.set_limit(30.0)
    assert fleet.wait_until(30.0, 5.0)
    v = fleet.vehicles[0]
    assert v.alt == pytest.approx(12.0) and v.mode == "AUTO.LOITER" and v.level is None
    times = []
    deadline = time.monotonic() + 3
    while len(times) < 5 and time.monotonic() < deadline:
        times += [m.time_boot_ms for m in gcs.poll() if m.get_type() == "GLOBAL_POSITION_INT"]
    fleet.clock.set_limit(40.0)
    while len(times) < 12 and time.monotonic() < deadline:
        times += [m.time_boot_ms for m in gcs.poll() if m.get_type() == "GLOBAL_POSITION_INT"]
    diffs = {b - a for a, b in itertools.pairwise(times)}
    assert diffs == {1000}, times
    mode = px4_custom_mode("AUTO.LAND")
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, base, (mode >> 16) & 0xFF, mode >> 24) == 0
    fleet.clock.set_limit(None)
    deadline = time.monotonic() + 3
    while v.armed and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not v.armed and v.alt == 0.0
    # legacy SET_MODE (MAVProxy / pymavlink) switches modes too
    gcs.send(M.MAVLink_set_mode_message(1, base, px4_custom_mode("AUTO.LOITER")))
    deadline = time.monotonic() + 2
    while v.mode != "AUTO.LOITER" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert v.mode == "AUTO.LOITER"


def test_garbage_and_wrong_target_ignored(fleet1) -> None:
    fleet, gcs = fleet1
    import os

    for _ in range(50):
        gcs.send_raw(os.urandom(200))
    gcs.send_raw(b"\xfd" * 300)
    gcs.send_raw(b"\xfe\x21" + b"\x00" * 40)  # a truncated v1 frame
    good = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    raw = bytearray(good.pack(gcs.mav))
    raw[-1] ^= 0xFF  # bad CRC: must be dropped
    gcs.send_raw(bytes(raw))
    # wrong target system: vehicle 1 must not arm
    gcs.send(M.MAVLink_command_long_message(2, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    gcs.send(M.MAVLink_command_long_message(1, 77, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    time.sleep(0.3)
    acks = [m for m in gcs.poll() if m.get_type() == "COMMAND_ACK"]
    assert acks == [] and not fleet.vehicles[0].armed
    # still alive and answering
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert fleet.vehicles[0].armed and not fleet.vehicles[1].armed
    assert fleet.running and fleet.stats()["rx_dropped"] >= 2
    hb = gcs.wait_heartbeat()
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
    assert struct.unpack("<I", struct.pack("<I", hb.custom_mode))[0] == px4_custom_mode("AUTO.LOITER")


def test_muted_fleet_sends_nothing_and_counts_exactly(fleet1) -> None:
    fleet, gcs = fleet1
    gcs.wait_heartbeat()
    fleet.set_muted(True)
    time.sleep(0.1)
    gcs.poll()
    sent = fleet.stats()["frames_sent"]
    time.sleep(0.7)  # more than one heartbeat period
    assert gcs.poll() == [] and fleet.stats()["frames_sent"] == sent
    fleet.set_muted(False)
    gcs.wait_heartbeat(2.0)


def test_mavutil_udpin_client() -> None:
    """pymavlink's own mavutil, connected the documented way (udpin:127.0.0.1:PORT)."""
    from pymavlink import mavutil

    base = free_base_port(1)
    with FleetEmulator(Scenario(), n_uavs=1, base_port=base, speed=100.0, params=DAY_PARAMS):
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base}", source_system=255, dialect="common")
        try:
            hb = conn.wait_heartbeat(timeout=5)
            assert hb is not None and conn.target_system == 1 and hb.get_srcComponent() == 1
            assert conn.flightmode == "LOITER"  # mavutil decodes PX4 custom modes
            pos = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=5)
            assert pos is not None and pos.relative_alt == 0
            conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
            assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        finally:
            conn.close()
