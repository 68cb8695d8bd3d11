"""``uav-twin twin`` fault and security flags as a real process, and --bind: vehicles
bind 127.0.0.1 unless told otherwise and print where they listen; bad fault / key / bind input
exits 2 with one line."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from support import Gcs, free_base_port
from uav_twin.twin.emulator.fleet import FleetEmulator
from uav_twin.twin.model.scenario import Scenario

M = mavlink
ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "uav_twin", "twin"]


def _run(*args: str, timeout: float = 40.0) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def _outside_ip() -> str | None:
    """This machine's address on a non-loopback interface, if it has one."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.connect(("10.255.255.255", 1))
        ip = s.getsockname()[0]
    except OSError:
        return None
    finally:
        s.close()
    return None if ip.startswith("127.") else ip


def _reachable(ip: str, port: int, gcs: Gcs) -> bool:
    """Does a command sent to ip:port get an answer (to the gcs socket)?"""
    msg = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    gcs.sock.sendto(msg.pack(gcs.mav), (ip, port))
    try:
        gcs.recv_type("COMMAND_ACK", 0.5, command=M.MAV_CMD_REQUEST_MESSAGE)
        return True
    except TimeoutError:
        return False


@pytest.mark.parametrize("bind", ["127.0.0.1", "0.0.0.0"])
def test_bind_default_is_loopback(bind: str) -> None:
    base = free_base_port(1)
    kw = {} if bind == "127.0.0.1" else {"bind": bind}
    with FleetEmulator(Scenario(), n_uavs=1, base_port=base, speed=10.0, **kw) as fleet:
        port = fleet.local_ports[0]
        assert fleet.links[0].sock.getsockname() == (bind, port)
        assert f"listens on {bind}:{port}" in fleet.describe()[0]
        with Gcs(base) as gcs:
            gcs.wait_heartbeat(3.0)
            assert _reachable("127.0.0.1", port, gcs)
            ip = _outside_ip()
            if ip is not None:  # reachable from outside only when bound there
                assert _reachable(ip, port, gcs) == (bind == "0.0.0.0")


def test_cli_prints_faults_and_signing_and_runs_the_day(tmp_path) -> None:
    key = tmp_path / "key"
    key.write_text("correct horse battery staple\n")
    base = free_base_port(3)
    r = _run(
        "--uavs", "3", "--base-port", str(base), "--speed", "max", "--exit-at-day-end",
        "--loss", "0.2", "--delay", "0.005", "--faulty-uavs", "0,2", "--signing-key", str(key),
        "--unsigned-uavs", "1", "--fault", "uav=2,at=10:30,battery=0.5", "--fault", "uav=0,at=9.25,motor=off",
        "--bind", "127.0.0.1", "--cloud", "11-14=0.3",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert "clouds 11-14=0.3" in lines[0] and " 1 0.3 0.3 0.3 1 " in lines[0]
    assert f"listens on 127.0.0.1:{base + 1000}" in lines[1] and "signed" in lines[1]
    assert "link faults loss=0.2,delay=5" in lines[1] and "fault motor_off at 09:15:00" in lines[1]
    assert "UNSIGNED" in lines[2] and "link faults" not in lines[2]
    assert "fault capacity 50 % at 10:30:00" in lines[3]
    assert "stopped at sim 2" in lines[-1] and "link faults lost" in lines[-1] and "rejected" in lines[-1]


def test_cli_bad_fault_and_security_input_exits_2(tmp_path) -> None:
    base = free_base_port(2)
    common = ["--uavs", "2", "--base-port", str(base)]
    for args, needle in (
        (["--loss", "1.5"], "loss"),
        (["--delay", "-1"], "delay"),
        (["--faulty-uavs", "0"], "give a link fault"),
        (["--loss", "0.1", "--faulty-uavs", "5"], "out of range"),
        (["--loss", "0.1", "--faulty-uavs", "x"], "vehicle index"),
        (["--fault", "uav=1,at=25:99,battery=0.5"], "HH:MM"),
        (["--fault", "uav=4,at=10:00,battery=off"], "out of range"),
        (["--signing-key", str(tmp_path / "nope")], "not found"),
        (["--unsigned-uavs", "1"], "only meaningful with --signing-key"),
        (["--bind", "999.1.1.1"], "cannot bind"),
        (["--cloud", "11-30=0.3"], "hours must lie"),
        (["--cloud", "12=1.5"], "in [0, 1]"),
        (["--cloud", "noon=0.5"], "H1-H2=FACTOR"),
    ):
        r = _run(*common, *args)
        assert r.returncode == 2, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and needle in r.stderr, (args, r.stderr)
        assert "Traceback" not in r.stderr
