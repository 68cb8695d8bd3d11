"""MAVSDK 4.1's failure plugin against the twin: it reads SYS_FAILURE_EN (INT32, as PX4)
and sends MAV_CMD_INJECT_FAILURE; the twin's battery and motor faults answer it.  The twin and
the client run in a spawned child (``support.answer_from_child``) that reports before MAVSDK's
native teardown, which can abort its process."""

from __future__ import annotations

import asyncio
import time

import pytest

pytest.importorskip("mavsdk.asyncio")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.failure import FailureAsync, FailureError, FailureType, FailureUnit

from support import answer_from_child, free_base_port
from uav_twin.twin.emulator.fleet import FleetEmulator
from uav_twin.twin.model.scenario import Scenario


def test_mavsdk_failure_plugin() -> None:
    answered, _ = answer_from_child(_scenario, timeout=60.0)
    assert answered == "every failure answered"


async def _scenario(deliver) -> None:
    await asyncio.wait_for(_inject_all(deliver), 40)


async def _inject_all(deliver) -> None:
    base = free_base_port(1)
    with FleetEmulator(Scenario(), n_uavs=1, base_port=base, speed=None, start_paused=True) as fleet:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as sdk:
            await sdk.add_any_connection(f"udpin://0.0.0.0:{base}")
            deadline = time.monotonic() + 10
            while await sdk.system_count() < 1:
                assert time.monotonic() < deadline, "no system"
                await asyncio.sleep(0.05)
            system = (await sdk.get_systems())[0]
            failure = FailureAsync(system)
            v = fleet.vehicles[0]
            # the plugin fetches SYS_FAILURE_EN when it starts: retry while that is in flight
            deadline = time.monotonic() + 10
            while True:
                try:
                    await failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 0)
                    break
                except FailureError as err:
                    assert time.monotonic() < deadline, f"inject: {err}"
                    await asyncio.sleep(0.2)
            assert v.no_climb
            await failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OK, 0)
            assert not v.no_climb
            await failure.inject(FailureUnit.SYSTEM_BATTERY, FailureType.SLOW, 0)
            assert v.cap == pytest.approx(0.5 * fleet.scenario.battery.capacity_wh)
            await failure.inject(FailureUnit.SYSTEM_BATTERY, FailureType.OFF, 0)
            assert v.failed and v.battery_fault == "off"
            with pytest.raises(FailureError):
                await failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
            failure.destroy()
            deliver("every failure answered")
