"""Random commands, mission items and parameters fed through a vehicle's real parser and
handlers: no handler may fail (a failure would silently drop the answer), the vehicle's state
stays sane, and the battery never goes below zero or above capacity."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from support import free_base_port
from uav_twin.twin.emulator.fleet import FleetEmulator
from uav_twin.twin.model.scenario import Scenario

M = mavlink
ADDR = ("127.0.0.1", 9)

floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from([0.0, 1.0, -1.0, 21196.0, 1e9, -2.0, 4.0]),
)
commands = st.sampled_from(
    [400, 22, 21, 20, 176, 300, 224, 178, 512, 520, 410, 511, 510, 246, 31337, 0, 65535]
)


@pytest.fixture(scope="module")
def link():
    fleet = FleetEmulator(Scenario(), n_uavs=2, base_port=free_base_port(2), speed=None)
    fleet.start()
    fleet.stop()  # keep the links, drive them from this thread only
    return fleet.links[0]


def _feed(link, msg) -> None:
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    before = link.rx_dropped
    link.on_datagram(msg.pack(mav), ADDR)
    assert link.rx_dropped == before, f"handler failed on {msg}"
    v = link.v
    assert 0.0 <= v.battery_wh <= v.cap
    assert v.alt >= 0.0 and math.isfinite(v.x) and math.isfinite(v.y)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(commands, st.lists(floats, min_size=7, max_size=7), st.booleans())
def test_random_commands(link, cmd, p, as_int) -> None:
    if as_int:
        x = int(p[4]) if math.isfinite(p[4]) and abs(p[4]) < 2e9 else 0
        y = int(p[5]) if math.isfinite(p[5]) and abs(p[5]) < 2e9 else 0
        msg = M.MAVLink_command_int_message(1, 1, 6, cmd, 0, 0, p[0], p[1], p[2], p[3], x, y, p[6])
    else:
        msg = M.MAVLink_command_long_message(1, 1, cmd, 0, *p)
    _feed(link, msg)
    link.v.advance(link.v.t + 5.0, stop_on_rate=False)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.sampled_from([16, 17, 19, 20, 21, 22, 93, 178, 183, 0]),
    st.sampled_from([0, 1, 2, 3, 5, 6, 10, 11, 255]),
    st.lists(floats, min_size=5, max_size=5),
    st.integers(-(2**31), 2**31 - 1),
    st.integers(-(2**31), 2**31 - 1),
)
def test_random_mission_items(link, cmd, frame, p, x, y) -> None:
    _feed(link, M.MAVLink_mission_count_message(1, 1, 1, 0))
    _feed(
        link,
        M.MAVLink_mission_item_int_message(1, 1, 0, frame, cmd, 0, 1, p[0], p[1], p[2], p[3], x, y, p[4], 0),
    )
    _feed(
        link,
        M.MAVLink_mission_item_message(
            1, 1, 0, frame, cmd, 0, 1, p[0], p[1], p[2], p[3], p[0], p[1], p[4], 0
        ),
    )
    _feed(link, M.MAVLink_mission_request_int_message(1, 1, 0, 0))
    _feed(link, M.MAVLink_mission_request_message(1, 1, 0, 0))
    _feed(link, M.MAVLink_command_long_message(1, 1, 300, 0, 0, 0, 0, 0, 0, 0, 0))
    link.v.advance(link.v.t + 3600.0, stop_on_rate=False)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(min_size=0, max_size=16), floats, st.integers(-(2**15), 2**15 - 1))
def test_random_params(link, name, value, index) -> None:
    _feed(link, M.MAVLink_param_set_message(1, 1, name, value, 9))
    _feed(link, M.MAVLink_param_request_read_message(1, 1, name, index))
    assert link.v.takeoff_alt >= 0.0 and math.isfinite(link.v.takeoff_alt)
