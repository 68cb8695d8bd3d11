"""``uav-twin twin`` as a real process: prints where vehicles listen, flies, exits cleanly."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from support import Gcs, free_base_port

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "uav_twin", "twin"]


def _run(*args: str, timeout: float = 20.0) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def test_cli_runs_and_stops_on_sigterm() -> None:
    base = free_base_port(2)
    gcs = [Gcs(base + i, target=i + 1) for i in range(2)]
    proc = subprocess.Popen(
        [*CLI, "--uavs", "2", "--base-port", str(base), "--speed", "max", "--start-paused"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        lines = [proc.stdout.readline() for _ in range(4)]  # type: ignore[union-attr]
        assert "2 UAVs" in lines[0] and "paused" in lines[0]
        assert f"sends to 127.0.0.1:{base}" in lines[1] and f"listens on 127.0.0.1:{base + 1000}" in lines[1]
        assert f"sends to 127.0.0.1:{base + 1}" in lines[2]
        assert lines[3].startswith("ready")
        for i, g in enumerate(gcs):
            hb = g.wait_heartbeat(5.0)
            assert hb.get_srcSystem() == i + 1
        assert gcs[1].command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        assert "stopped at sim" in out and "Traceback" not in err
    finally:
        if proc.poll() is None:
            proc.kill()
        for g in gcs:
            g.close()


def test_cli_bad_input_exits_2_with_one_line() -> None:
    for args, needle in (
        (["--uavs", "2", "--speed", "fast"], "--speed"),
        (["--uavs", "2", "--speed", "-3"], "--speed"),
        (["--uavs", "0"], "--uavs"),
        (["--scenario", "/nonexistent/scenario.toml"], "scenario file not found"),
    ):
        r = _run(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and needle in r.stderr, r.stderr
    base = free_base_port(2)
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", base + 1001))
    try:
        r = _run("--uavs", "2", "--base-port", str(base))
    finally:
        busy.close()
    assert r.returncode == 2 and "already in use" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_cli_autopilot_ardupilot() -> None:
    base = free_base_port(1)
    with Gcs(base) as gcs:
        proc = subprocess.Popen(
            [*CLI, "--uavs", "1", "--base-port", str(base), "--speed", "10", "--autopilot", "ardupilot"],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            first = proc.stdout.readline()  # type: ignore[union-attr]
            assert "1 UAVs as ardupilot" in first and "ardupilot, sysid 1" in proc.stdout.readline()  # type: ignore[union-attr]
            hb = gcs.wait_heartbeat(5.0)
            assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0  # STABILIZE
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.communicate(timeout=10)
    r = _run("--autopilot", "apm")
    assert r.returncode == 2 and "--autopilot" in r.stderr
