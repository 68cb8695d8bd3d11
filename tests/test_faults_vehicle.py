"""Vehicle faults: scheduled faults at their exact instant, MAV_CMD_INJECT_FAILURE over
real loopback UDP (pymavlink), a cloudy hour harvesting less, and the --fault spec."""

from __future__ import annotations

import math
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from support import DAY_PARAMS, PX4_DISARM_AFTER_TOUCHDOWN_S, Gcs, free_base_port, schedule_mission
from uav_twin.twin.emulator.faults import VehicleFault, apply_clouds, parse_index_list
from uav_twin.twin.emulator.fleet import FleetEmulator
from uav_twin.twin.emulator.vehicle import MissionItem, Vehicle
from uav_twin.twin.model import physics as ph
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import Scenario

M = mavlink


def _items(tuples: list[tuple]) -> list[MissionItem]:
    return [
        MissionItem(seq, fr, cmd, 0, 1, p1, p2, p3, p4, x, y, z, local=None, rel_alt=float(z))
        for seq, (cmd, fr, p1, p2, p3, p4, x, y, z) in enumerate(tuples)
    ]


def _flying(s: Scenario, schedule: list[int]) -> Vehicle:
    v = Vehicle(s, 0, params=DAY_PARAMS)
    v.set_mission(_items(schedule_mission(s, schedule)))
    v.start_mission(0)
    return v


def test_scheduled_capacity_loss_is_exact() -> None:
    s = Scenario().override(**{"battery.initial_wh": 200.0})
    sched = [0] * 8 + [2] * 6 + [0]
    clean, broken = _flying(s, sched), _flying(s, sched)
    broken.schedule_fault(10.5 * 3600.0, "capacity", 0.5)
    clean.advance(10.5 * 3600.0)
    broken.advance(10.5 * 3600.0)
    assert broken.battery_wh == pytest.approx(0.5 * clean.battery_wh, abs=1e-9)
    assert broken.cap == pytest.approx(0.5 * s.battery.capacity_wh)
    assert broken.fault_lost_wh == pytest.approx(0.5 * clean.battery_wh, abs=1e-9)
    assert broken.faults_applied == [(10.5 * 3600.0, "capacity=0.5")]
    assert any("capacity dropped to 50 %" in e[2] for e in broken.outbox if e[0] == "text")
    broken.advance(14 * 3600.0)
    assert broken.battery_wh <= broken.cap + 1e-9  # clipped at the smaller capacity from now on


def test_scheduled_battery_failure_lands() -> None:
    s = Scenario()
    v = _flying(s, [0] * 8 + [2] * 8 + [0])
    v.schedule_fault(13 * 3600.0, "battery_off")
    v.advance(13 * 3600.0)
    assert v.failed and v.battery_wh == 0.0 and v.battery_fault == "off" and v.mode == "AUTO.LAND"
    assert any("Battery failure (injected) at 13:00:00" in e[2] for e in v.outbox if e[0] == "text")
    v.advance(14 * 3600.0)
    assert v.alt == 0.0 and not v.armed
    assert v.deficit_wh == pytest.approx(float(ph.transit_energy(s, 2, 0)), rel=1e-6)
    assert v.arm(True) != 0


def test_motor_failure_stops_climbs() -> None:
    s = Scenario()
    v = _flying(s, [0] * 8 + [2] + [0])
    v.schedule_fault(8 * 3600.0 + 60.0, "motor_off")  # a minute into the climb to the charging level
    v.advance(8.5 * 3600.0)
    h_stop = 60.0 * s.airframe.v_up
    assert v.alt == pytest.approx(h_stop) and v.no_climb and not v.vertical
    assert v.takeoff() != 0  # climbs refused
    v.advance(10 * 3600.0 + PX4_DISARM_AFTER_TOUCHDOWN_S)  # 09:00 land: descents still work
    assert v.alt == 0.0 and not v.armed
    v.inject("motor_ok")
    assert not v.no_climb and [k for _t, k in v.faults_applied] == ["motor_off", "motor_ok"]


def test_motor_failure_on_the_ground_stays_there() -> None:
    s = Scenario()
    v = Vehicle(s, 0)
    v.inject("motor_off")
    far = MissionItem(0, 6, 22, 0, 1, 0, 0, 0, 0, 1, 1, 50.0, local=(500.0, 0.0), rel_alt=50.0)
    v.set_mission([far])
    v.start_mission(0)
    v.advance(600.0)
    assert (v.x, v.y, v.alt) == (0.0, 0.0, 0.0) and v.used_wh == 0.0
    assert any("Climb refused" in e[2] for e in v.outbox if e[0] == "text")


def test_cloudy_hour_harvests_less() -> None:
    cf = [1.0] * 24
    cf[12] = 0.3
    clear = Scenario().override(**{"battery.initial_wh": 100.0})
    cloudy = clear.override(**{"solar.cloud_factor": tuple(cf)})
    got = {}
    for name, s in (("clear", clear), ("cloudy", cloudy)):
        v = _flying(s, [0] * 12 + [2] * 2 + [0])  # climbs at 12:00 with 100 Wh: never full
        v.advance(12.5 * 3600.0)
        h0 = v.harvested_wh
        v.advance(12.75 * 3600.0)
        got[name] = (v.harvested_wh - h0, v.harvest_power_now(), v.battery_wh < v.cap)
    e_clear = float(ph.harvest_energy(clear, 12.5, 12.75))
    assert got["clear"][0] == pytest.approx(e_clear, rel=1e-9) and got["clear"][2]
    assert got["cloudy"][0] == pytest.approx(0.3 * e_clear, rel=1e-9) and got["cloudy"][2]
    assert got["cloudy"][1] == pytest.approx(0.3 * got["clear"][1], rel=1e-9)
    assert float(ph.harvest_power(cloudy, 12.5)) == pytest.approx(0.3 * float(ph.harvest_power(clear, 12.5)))
    # the CLI's --cloud builds the same factors
    assert apply_clouds((), 24, ["12=0.3"]) == tuple(cf)
    assert apply_clouds(tuple(cf), 24, ["11-13=0.5"])[10:14] == (1.0, 0.5, 0.5, 1.0)


def test_fault_specs() -> None:
    assert VehicleFault.parse("uav=2,at=10:30,battery=0.5") == VehicleFault(2, 37800.0, "capacity", 0.5)
    assert VehicleFault.parse("uav=0, at=13:00:30, battery=off") == VehicleFault(0, 46830.0, "battery_off")
    assert VehicleFault.parse("uav=1,at=9.25,motor=off") == VehicleFault(1, 33300.0, "motor_off")
    assert VehicleFault.parse("uav=1,at=25:00,battery=40%").value == pytest.approx(0.4)
    assert parse_index_list("0, 2", "--x") == {0, 2}
    for bad, words in [
        ("uav=1,battery=0.5", "needs at="),
        ("uav=x,at=10:00,motor=off", "not a vehicle index"),
        ("uav=-1,at=10:00,motor=off", "0-based"),
        ("uav=1,at=10:75,motor=off", "HH:MM"),
        ("uav=1,at=10:00,battery=1.5", "capacity left"),
        ("uav=1,at=10:00,battery=0", "capacity left"),
        ("uav=1,at=10:00,motor=slow", "motor= takes"),
        ("uav=1,at=10:00", "exactly one"),
        ("uav=1,at=10:00,battery=off,motor=off", "exactly one"),
        ("uav=1,at=10:00,cloud=0.5", "NAME=VALUE"),
    ]:
        with pytest.raises(UavTwinError, match=words):
            VehicleFault.parse(bad)
    with pytest.raises(UavTwinError, match="out of range"):
        FleetEmulator(Scenario(), n_uavs=2, faults=[VehicleFault(5, 0.0, "motor_off")])
    with pytest.raises(UavTwinError, match="0-based"):
        parse_index_list("1,a", "--unsigned-uavs")


def _param_int(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


def test_inject_failure_over_mavlink() -> None:
    base = free_base_port(1)
    with FleetEmulator(Scenario(), n_uavs=1, base_port=base, speed=None, start_paused=True) as fleet:
        gcs = Gcs(base)
        try:
            gcs.wait_heartbeat(3.0)
            v = fleet.vehicles[0]
            inject = M.MAV_CMD_INJECT_FAILURE
            # SYS_FAILURE_EN: INT32 (PX4's byte-wise encoding), 1 by default; 0 disables injection
            gcs.send(M.MAVLink_param_request_read_message(1, 1, b"SYS_FAILURE_EN", -1))
            pv = gcs.recv_type("PARAM_VALUE")
            assert pv.param_type == M.MAV_PARAM_TYPE_INT32 and _param_int(pv.param_value) == 1
            zero = struct.unpack("<f", struct.pack("<i", 0))[0]
            gcs.send(M.MAVLink_param_set_message(1, 1, b"SYS_FAILURE_EN", zero, M.MAV_PARAM_TYPE_INT32))
            assert _param_int(gcs.recv_type("PARAM_VALUE").param_value) == 0
            assert gcs.command(inject, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF) == M.MAV_RESULT_DENIED
            one = struct.unpack("<f", struct.pack("<i", 1))[0]
            gcs.send(M.MAVLink_param_set_message(1, 1, b"SYS_FAILURE_EN", one, M.MAV_PARAM_TYPE_INT32))
            assert _param_int(gcs.recv_type("PARAM_VALUE").param_value) == 1
            # a unit the twin does not model
            assert (
                gcs.command(inject, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OFF) == M.MAV_RESULT_UNSUPPORTED
            )
            # motor: cannot climb (takeoff denied) until FAILURE_TYPE_OK
            assert (
                gcs.command(inject, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF) == M.MAV_RESULT_ACCEPTED
            )
            assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == M.MAV_RESULT_DENIED
            assert (
                gcs.command(inject, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OK) == M.MAV_RESULT_ACCEPTED
            )
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == M.MAV_RESULT_ACCEPTED
            # battery capacity: param4 = % left (default 50 %)
            e0 = v.battery_wh
            r = gcs.command(inject, M.FAILURE_UNIT_SYSTEM_BATTERY, M.FAILURE_TYPE_SLOW, 0, 40)
            assert r == M.MAV_RESULT_ACCEPTED
            assert v.cap == pytest.approx(0.4 * fleet.scenario.battery.capacity_wh)
            assert v.battery_wh == pytest.approx(0.4 * e0, rel=1e-6)
            r = gcs.command(inject, M.FAILURE_UNIT_SYSTEM_BATTERY, M.FAILURE_TYPE_INTERMITTENT)
            assert r == M.MAV_RESULT_ACCEPTED
            assert v.cap == pytest.approx(0.2 * fleet.scenario.battery.capacity_wh)
            # battery off: failsafe landing, reported
            fleet.clock.resume()
            fleet.clock.set_limit(60.0)
            assert (
                gcs.command(inject, M.FAILURE_UNIT_SYSTEM_BATTERY, M.FAILURE_TYPE_OFF)
                == M.MAV_RESULT_ACCEPTED
            )
            txt = gcs.recv(lambda m: m.get_type() == "STATUSTEXT" and "Battery failure" in m.text)
            assert txt.severity == M.MAV_SEVERITY_CRITICAL
            assert v.failed and v.mode == "AUTO.LAND"
            bs = gcs.recv_type("BATTERY_STATUS", 5.0)
            assert bs.charge_state == M.MAV_BATTERY_CHARGE_STATE_FAILED
            assert (
                gcs.command(inject, M.FAILURE_UNIT_SYSTEM_BATTERY, M.FAILURE_TYPE_OK) == M.MAV_RESULT_DENIED
            )
            fleet.clock.set_limit(None)
            deadline = time.monotonic() + 5
            while v.armed and time.monotonic() < deadline:
                time.sleep(0.01)
            assert v.alt == 0.0 and not v.armed
        finally:
            gcs.close()


def test_schedule_fault_at_run_time() -> None:
    base = free_base_port(2)
    faults = [VehicleFault.parse("uav=1,at=00:10,battery=0.25")]
    with FleetEmulator(
        Scenario(), n_uavs=2, base_port=base, speed=None, start_paused=True, faults=faults
    ) as f:
        f.schedule_fault(0, "capacity", 0.5)  # now
        f.schedule_fault(0, "motor_off", at_s=1200.0)
        f.clock.resume()
        f.clock.set_limit(1800.0)
        assert f.wait_until(1800.0, 10.0)
        time.sleep(0.05)
        v0, v1 = f.vehicles
        assert [k for _t, k in v0.faults_applied] == ["capacity=0.5", "motor_off"]
        assert v0.faults_applied[1][0] == pytest.approx(1200.0)
        assert v1.faults_applied == [(600.0, "capacity=0.25")]
        with pytest.raises(UavTwinError):
            f.schedule_fault(0, "capacity", 2.0)
