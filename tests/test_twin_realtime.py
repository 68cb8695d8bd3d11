"""``uav-twin twin`` alone runs at real time unless ``--speed`` asks for faster; the twin that
``uav-twin run`` embeds keeps ``run``'s own default speed."""

from __future__ import annotations

import signal
import subprocess
import time

from pymavlink.dialects.v20 import common as mavlink

from support import Gcs, free_base_port, uav_twin_argv
from uav_twin.cli import build_parser


def _boot_ms(gcs: Gcs) -> int:
    """The vehicle's time_boot_ms (simulated) from a SYSTEM_TIME asked for now."""
    gcs.queue.clear()
    gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_SYSTEM_TIME)
    return int(gcs.recv_type("SYSTEM_TIME", 5.0).time_boot_ms)


def test_twin_alone_keeps_the_wall_clocks_pace_by_default() -> None:
    base = free_base_port(1)
    with Gcs(base) as gcs:
        argv = uav_twin_argv("twin", "--uavs", "1", "--base-port", str(base))  # no --speed
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
        try:
            first = proc.stdout.readline()  # type: ignore[union-attr]
            assert "speed 1x (the 24 h day in 86400 s)" in first, first
            gcs.wait_heartbeat(10.0)
            t0, wall0 = _boot_ms(gcs), time.monotonic()
            time.sleep(2.0)
            t1 = _boot_ms(gcs)
            wall = time.monotonic() - wall0
            # at 720x, 2 s of wall would be 24 simulated minutes; at real time never more than the wall
            assert 0 < (t1 - t0) / 1000.0 <= wall + 1.0, (t0, t1, wall)
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.communicate(timeout=10)
    assert proc.returncode == 0


def test_faster_on_request_and_run_unchanged() -> None:
    parser = build_parser()
    assert parser.parse_args(["twin"]).speed == "1"
    assert parser.parse_args(["twin", "--speed", "60"]).speed == "60"
    assert parser.parse_args(["twin", "--speed", "max"]).speed == "max"
    assert parser.parse_args(["run"]).speed == "720"  # the embedded twin: run's own pace
