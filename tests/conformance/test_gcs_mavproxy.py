"""MAVProxy (headless, its default modules) against the ArduPilot twin and ArduCopter SITL: it reads
the parameters by MAVLink FTP from both ("Received N parameters (ftp)", ``@PARAM/param.pck``), and
a parameter it then shows has the value the vehicle has.  The twin runs at 10x."""

from __future__ import annotations

import contextlib
import re
from pathlib import Path

import pytest
from conftest import SPEEDUP, sitl_build
from test_twin_mavproxy import _read_until

from support import MAVPROXY, free_base_port, start_mavproxy, stop_mavproxy
from uav_twin.missions.sitl import SitlFleet
from uav_twin.twin.emulator.fleet import FleetEmulator
from uav_twin.twin.model.scenario import Scenario

pytestmark = [
    pytest.mark.sitl,  # flies a SITL build: run apart from the rest (tests/conftest.py)
    pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed (pip install MAVProxy)"),
]
#: wall s MAVProxy has to say it received the parameters (ArduCopter SITL sends 1300 by FTP)
RECEIVED_WALL_S = 90.0


def _mavproxy_params(kind: str, tmp: Path) -> tuple[str, str]:
    """(how MAVProxy received the parameters, what ``param show DISARM_DELAY`` printed)."""
    s = Scenario()
    base = free_base_port(1)
    with contextlib.ExitStack() as stack:
        if kind == "twin":
            stack.enter_context(FleetEmulator(s, n_uavs=1, base_port=base, speed=10.0, autopilot="ardupilot"))
            port = base
        else:
            home = (s.site.origin_lat, s.site.origin_lon, s.site.origin_alt)
            fleet = stack.enter_context(
                SitlFleet(
                    sitl_build("ardupilot"),
                    [home],
                    speedup=SPEEDUP["ardupilot"],
                    base_port=base,
                )
            )
            port = fleet.vehicles[0].port
        mp = start_mavproxy(f"udpin:127.0.0.1:{port}", tmp)
        stack.callback(stop_mavproxy, mp)
        seen: list[str] = []
        assert _read_until(mp, "parameters", RECEIVED_WALL_S, seen), "".join(seen)
        received = re.search(r"Received \d+ parameters \((\w+)\)", "".join(seen))
        for _ in range(10):  # a command typed while MAVProxy is still busy may go unread
            mp.stdin.write("param show DISARM_DELAY\n")  # type: ignore[union-attr]
            mp.stdin.flush()  # type: ignore[union-attr]
            if _read_until(mp, "DISARM_DELAY ", 3.0, seen):
                break
        return (received.group(1) if received else "".join(seen[-5:])), seen[-1].split()[-1]


@pytest.mark.parametrize("autopilot", ["ardupilot"])  # PX4 serves no parameter file
def test_mavproxy_reads_the_parameters_by_ftp(autopilot: str, tmp_path: Path) -> None:
    got = {k: _mavproxy_params(k, tmp_path) for k in ("twin", "sitl")}
    assert got["twin"] == got["sitl"] == ("ftp", "10"), got
