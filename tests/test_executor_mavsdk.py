"""The mission the executor uploads reads back identically through MAVSDK's mission_raw."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from support import answer_from_child, free_base_port

pytest.importorskip("mavsdk.asyncio")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

from uav_twin.missions import gcs
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.dialects import plan_missions
from uav_twin.missions.items import f32
from uav_twin.twin.emulator.fleet import FleetEmulator

SCHEDULE = [[1, 0], [2, 1], [1, 1], [0, 2]]


def test_uploaded_missions_read_back_identically_through_mavsdk():
    plan = demo_plan(SCHEDULE, spread_m=80.0)
    missions = plan_missions(plan)
    base = free_base_port(plan.n_uavs)
    with FleetEmulator(plan.scenario, n_uavs=plan.n_uavs, base_port=base, speed=None, start_paused=True):
        # 1. the executor's own upload path: concurrent upload + read-back comparison
        with gcs.GroundStation.listen([("127.0.0.1", base + i) for i in range(plan.n_uavs)]) as gs:
            assert gs.wait_heartbeats(10.0) == []
            assert gcs.upload_and_verify(gs, missions) == [None] * plan.n_uavs
        # 2. MAVSDK, on the same UDP ports, downloads what the vehicles hold
        downloaded, _ = answer_from_child(_download, base, plan.n_uavs, timeout=90.0)
    assert sorted(downloaded) == list(range(1, plan.n_uavs + 1))
    for sysid, items in downloaded.items():
        want = missions[sysid - 1]
        assert len(items) == len(want)
        for d, w in zip(items, want, strict=True):
            assert d[:7] == (w.seq, w.frame, w.command, w.autocontinue, w.x, w.y, w.mission_type)
            for a, b in zip(d[7:], (w.param1, w.param2, w.param3, w.param4, w.z), strict=True):
                assert (math.isnan(a) and math.isnan(b)) or f32(a) == f32(b)


async def _download(deliver, base: int, n: int) -> None:
    """MAVSDK (in the child process of ``answer_from_child``) downloads every vehicle's mission and
    delivers {sysid: [(seq, frame, command, autocontinue, x, y, mission_type, param1..4, z)]}
    before the client is torn down."""
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    sdk = Mavsdk(cfg)
    try:
        for i in range(n):
            await sdk.add_any_connection(f"udpin://127.0.0.1:{base + i}")
        deadline = time.monotonic() + 15
        while await sdk.system_count() < n:
            assert time.monotonic() < deadline, "MAVSDK did not discover every vehicle"
            await asyncio.sleep(0.05)
        out = {}
        for sy in await sdk.get_systems():
            items = await asyncio.wait_for(MissionRawAsync(sy).download_mission(), 60)
            out[await sy.get_system_id()] = [
                (d.seq, d.frame, d.command, d.autocontinue, d.x, d.y, d.mission_type,
                 d.param1, d.param2, d.param3, d.param4, d.z)
                for d in items
            ]  # fmt: skip
        deliver(out)
    finally:
        sdk.destroy()
