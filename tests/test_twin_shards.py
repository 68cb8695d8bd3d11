"""The embedded twin sharded over processes: each shard flies its share of the fleet as the whole fleet
would (sysid, home, ports), and a day flown on shards is the day flown on one process."""

from __future__ import annotations

import time

import pytest
from pymavlink import mavutil

from support import free_base_port
from uav_twin.missions.config import RunConfig, TwinConfig
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.executor import run_plan
from uav_twin.missions.twinproc import FleetShards
from uav_twin.twin.emulator.fleet import FleetEmulator
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import Scenario

SCHEDULE = [
    [1, 0, 0, 2, 0],
    [1, 1, 0, 2, 1],
    [0, 1, 2, 0, 1],
    [0, 0, 1, 0, 0],
]


def test_a_shard_is_its_share_of_the_fleet():
    s = Scenario().override(**{"fleet.n_uavs": 5})
    whole = FleetEmulator(s, n_uavs=5, base_port=free_base_port(5))
    base = free_base_port(5)
    part = FleetEmulator(s, n_uavs=2, base_port=base, first_uav=3)
    assert [v.sysid for v in part.vehicles] == [4, 5]
    assert [v.home for v in part.vehicles] == [v.home for v in whole.vehicles[3:]]
    assert part.base_port == base + 3 and part.vehicle_port_base == base + 3 + 1000
    with pytest.raises(UavTwinError, match="first_uav"):
        FleetEmulator(s, n_uavs=2, first_uav=249)


def test_shards_answer_as_one_fleet_over_udp():
    s = Scenario().override(**{"fleet.n_uavs": 5})
    base = free_base_port(5)
    fleet = FleetShards(s, 5, base, None, shards=2)  # as fast as the limit lets it
    try:
        assert [p.clock is not None for p in fleet.parts] == [True, True] and fleet.first == [0, 2]
        seen = {}
        for i in range(5):
            m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base + i}", source_system=255)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
            assert hb is not None, i
            seen[i] = hb.get_srcSystem()
            m.close()
        assert seen == {i: i + 1 for i in range(5)}  # vehicle i sends to base + i as sysid i + 1
        fleet.clock.set_limit(600.0)
        fleet.clock.resume()
        deadline = time.monotonic() + 30
        while fleet.stats()["sim_s"] < 600.0 - 1e-6 and time.monotonic() < deadline:
            time.sleep(0.05)
        st = fleet.stats()
        assert st["sim_s"] == pytest.approx(600.0) and len(st["vehicles"]) == 5
        assert st["frames_sent"] > 0 and st["heartbeat_max_gap_s"] > 0
    finally:
        fleet.stop()


def test_a_day_on_two_shards_is_the_day_on_one_process(tmp_path):
    plan = demo_plan(SCHEDULE, spread_m=60.0)
    runs = {}
    for k in (1, 2):
        opts = RunConfig.headless(free_base_port(5), twin=TwinConfig(shards=k))
        runs[k] = run_plan(plan, tmp_path / f"k{k}" / "day.mcap", opts).summary
    one, two = runs[1], runs[2]
    assert two["totals"]["schedule_followed"] and two["totals"]["items_missed"] == 0
    for key in ("served_users", "harvest_wh", "consumption_wh", "objective"):
        assert two["totals"][key] == pytest.approx(one["totals"][key], abs=0.05), key
    for a, b in zip(one["uavs"], two["uavs"], strict=True):
        assert b["battery_end_wh"] == pytest.approx(a["battery_end_wh"], abs=0.05)
