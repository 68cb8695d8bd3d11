"""MAVSDK 4 (the native binding, asyncio API) against the running fleet: discovery of 3
vehicles on 3 ports, telemetry, mission_raw upload/download/progress, action arm/takeoff/land.
The fleet and the client run in a spawned child (``support.answer_from_child``) that reports
before MAVSDK's native teardown, which can abort its process."""

from __future__ import annotations

import asyncio
import contextlib
import time

import pytest

mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync  # noqa: E402

from support import LINK_LOST_S, answer_from_child, free_base_port  # noqa: E402
from uav_twin.twin.emulator.fleet import FleetEmulator  # noqa: E402
from uav_twin.twin.model.scenario import Scenario  # noqa: E402


async def _until(fn, timeout: float = 10.0, every: float = 0.05):
    deadline = time.monotonic() + timeout
    while True:
        value = await fn()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"condition not met: {fn}")
        await asyncio.sleep(every)


def test_mavsdk_three_vehicles() -> None:
    answered, _ = answer_from_child(_scenario, timeout=100.0)
    assert answered == "three vehicles flown"


async def _scenario(deliver) -> None:
    await asyncio.wait_for(_fly_three(deliver), 80)


async def _fly_three(deliver) -> None:
    s = Scenario()
    base = free_base_port(3)
    fleet = FleetEmulator(s, n_uavs=3, base_port=base, speed=20.0)
    fleet.start()
    try:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as sdk:
            for i in range(3):
                await sdk.add_any_connection(f"udpin://0.0.0.0:{base + i}")

            async def three():
                return await sdk.system_count() >= 3

            await _until(three, 10)
            systems = {await sy.get_system_id(): sy for sy in await sdk.get_systems()}
            assert sorted(systems) == [1, 2, 3]

            # --- telemetry of every vehicle on the ground at its home
            for sysid, sy in systems.items():
                tel = TelemetryAsync(sy)

                async def pos_ok(tel=tel):
                    p = await tel.position()
                    return p if p.latitude_deg == p.latitude_deg else None  # not NaN

                p = await _until(pos_ok)
                lat, lon = fleet.frame.to_geodetic((sysid - 1) * s.site.home_spacing_m, 0.0, 0.0)
                assert p.latitude_deg == pytest.approx(lat, abs=1e-6)
                assert p.longitude_deg == pytest.approx(lon, abs=1e-6)
                assert p.relative_altitude_m == pytest.approx(0.0, abs=0.01)

                async def batt_ok(tel=tel):
                    b = await tel.battery()
                    return b if b.remaining_percent == b.remaining_percent else None

                b = await _until(batt_ok)
                assert b.remaining_percent == pytest.approx(100.0)
                assert await tel.armed() is False

                async def ground(tel=tel):
                    return await tel.landed_state() == LandedState.ON_GROUND

                await _until(ground)

                async def healthy(tel=tel):
                    h = await tel.health()
                    return h.is_armable and h.is_global_position_ok and h.is_home_position_ok

                await _until(healthy)
                assert await tel.flight_mode() == FlightMode.HOLD
                assert await tel.in_air() is False

            # --- mission_raw on vehicle 2: upload, download, run to finished
            sy = systems[2]
            mr = MissionRawAsync(sy)
            tel2 = TelemetryAsync(sy)
            hx = s.site.home_spacing_m
            lat_wp, lon_wp = fleet.frame.to_geodetic(hx + 60.0, 40.0, 20.0)
            items = [
                MissionItem(0, 6, 22, 1, 1, 0.0, 0.0, 0.0, float("nan"), 0, 0, 20.0, 0),
                MissionItem(
                    1, 6, 16, 0, 1, 2.0, 0.0, 0.0, float("nan"), int(lat_wp * 1e7), int(lon_wp * 1e7), 20.0, 0
                ),
                MissionItem(2, 6, 21, 0, 1, 0.0, 0.0, 0.0, float("nan"), 0, 0, 0.0, 0),
            ]
            await mr.upload_mission(items)
            down = await mr.download_mission()
            assert [(d.seq, d.command, d.x, d.y) for d in down] == [
                (i.seq, i.command, i.x, i.y) for i in items
            ]
            assert [d.z for d in down] == pytest.approx([i.z for i in items])
            progress: list[tuple[int, int]] = []

            async def watch():
                async for pr in mr.subscribe_mission_progress():
                    progress.append((pr.current, pr.total))

            watcher = asyncio.create_task(watch())
            await ActionAsync(sy).arm()
            await mr.start_mission()

            async def in_mission():
                return await tel2.flight_mode() == FlightMode.MISSION

            await _until(in_mission, 5)
            await _until(mr.is_mission_finished, 30)

            async def last_progress():  # its stream may bring the last update after the answer above
                return bool(progress) and progress[-1] == (3, 3)

            with contextlib.suppress(TimeoutError):
                await _until(last_progress, 5)
            watcher.cancel()
            assert progress and progress[-1] == (3, 3)
            v2 = fleet.vehicles[1]
            assert (v2.x, v2.y) == pytest.approx((hx + 60.0, 40.0), abs=0.05)
            assert v2.alt == 0.0

            async def disarmed():  # COM_DISARM_LAND (2 s) after the mission ended on the ground
                return not await tel2.armed()

            await _until(disarmed, 10)
            assert not v2.armed

            # --- action plugin on vehicle 3: arm, take off, land
            sy = systems[3]
            act = ActionAsync(sy)
            tel3 = TelemetryAsync(sy)
            await act.set_takeoff_altitude(15.0)
            assert await act.get_takeoff_altitude() == pytest.approx(15.0)
            await act.arm()

            async def armed():
                return await tel3.armed()

            await _until(armed, 5)
            await act.takeoff()

            async def up():
                p = await tel3.position()
                return p.relative_altitude_m > 14.9 and await tel3.in_air()

            await _until(up, 10)
            await act.land()

            async def down_again():
                return await tel3.landed_state() == LandedState.ON_GROUND and not await tel3.armed()

            await _until(down_again, 10)
            assert fleet.vehicles[2].alt == 0.0
            assert fleet.stats()["heartbeat_max_gap_s"] < LINK_LOST_S
            deliver("three vehicles flown")
    finally:
        fleet.stop()
