"""The energy shadow: the paper's power model over a vehicle's flown motion, in simulated time."""

from __future__ import annotations

import pytest

from uav_twin.missions.shadow import EnergyShadow
from uav_twin.twin.model import physics
from uav_twin.twin.model.scenario import Scenario


def _fly(sh: EnergyShadow, t0: float, t1: float, alt: float, on_ground: bool | None, dt: float = 0.5) -> None:
    for k in range(round((t1 - t0) / dt) + 1):
        sh.sample(t0 + k * dt, alt, 0.0, 0.0, on_ground)


def test_hover_costs_the_hover_power_and_the_ground_nothing_whatever_the_barometer_says() -> None:
    s = Scenario()
    sh = EnergyShadow(s, 500.0, 0.0)
    _fly(sh, 0.0, 3600.0, s.levels.serve, on_ground=False)
    assert sh.used_wh == pytest.approx(float(physics.hover_power(s)), rel=1e-6)
    used = sh.used_wh
    # on the ground, the barometer 3 m off (PX4 SIH drifts by metres): the landed state says ground
    _fly(sh, 3600.0, 7200.0, 3.0, on_ground=True)
    assert sh.used_wh == pytest.approx(used)
    # without a landed state, 3 m above home counts as flying
    _fly(sh, 7200.0, 7300.0, 3.0, on_ground=None)
    assert sh.used_wh > used


def test_holding_at_the_charging_level_harvests() -> None:
    s = Scenario()
    sh = EnergyShadow(s, 300.0, 11 * 3600.0)
    _fly(sh, 11 * 3600.0, 12 * 3600.0, s.levels.charge - s.levels.ground, on_ground=False)
    assert sh.harvest_wh == pytest.approx(float(physics.harvest_energy(s, 11.0, 12.0)), rel=1e-6)
    assert sh.battery_wh == pytest.approx(300.0 + sh.harvest_wh - sh.used_wh)
