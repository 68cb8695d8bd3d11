"""17 UAVs at --speed max for a few wall seconds: heartbeats never late, fast simulated time,
and a finite speed keeps pace with the wall clock."""

from __future__ import annotations

import selectors
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from twin.fleet import FleetEmulator
from twin.scenario import Scenario
from twin.testing import Gcs, free_base_port, schedule_mission

M = mavlink


def test_seventeen_uavs_max_speed_heartbeats_on_time() -> None:
    n = 17
    s = Scenario()
    base = free_base_port(n)
    gcs = [Gcs(base + i, target=i + 1) for i in range(n)]
    fleet = FleetEmulator(s, n_uavs=n, base_port=base, speed=None, start_paused=True)
    fleet.start()
    try:
        for i, g in enumerate(gcs):
            g.wait_heartbeat(5.0)
            sched = [0] * (3 + i % 3) + [1] * 2 + [2] * 8 + [1] * 2 + [0] * 9
            assert g.upload(schedule_mission(s, sched)) == M.MAV_MISSION_ACCEPTED
        fleet.clock.set_limit(0.0)  # every vehicle starts at exactly 00:00
        for g in gcs:
            assert g.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
        sel = selectors.DefaultSelector()
        for i, g in enumerate(gcs):
            g.sock.setblocking(False)
            sel.register(g.sock, selectors.EVENT_READ, i)
        last = [time.monotonic()] * n
        gap = [0.0] * n
        fleet.clock.set_limit(None)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.0:
            for key, _ in sel.select(0.05):
                i = key.data
                for _ in range(256):  # bounded, so a flood never starves the time check
                    try:
                        data = key.fileobj.recv(65535)  # type: ignore[union-attr]
                    except BlockingIOError:
                        break
                    j = 0
                    while j + 12 <= len(data) and data[j] == 0xFD:
                        if data[j + 7] == 0 and data[j + 8] == 0 and data[j + 9] == 0:
                            now = time.monotonic()
                            gap[i] = max(gap[i], now - last[i])
                            last[i] = now
                        j += data[j + 1] + 12
        wall = time.monotonic() - t0
        sim = fleet.clock.now()
        # In-process, this client shares the GIL with the twin's loop, so what it receives is
        # not a fair view of the heartbeats: the twin's own record is asserted here, and the
        # client's view is tested against a twin in its own process below.
        assert max(gap) < 10.0, gap
        # the 1440x target is measured by bench/bench_twin.py; here only a load-proof floor
        assert sim / wall > 720, f"only {sim / wall:.0f}x"
        assert fleet.stats()["heartbeat_max_gap_s"] < 1.0
        climbed = [v for v in fleet.vehicles if v.used_wh > 0]
        assert climbed, "no vehicle flew"
    finally:
        fleet.stop()
        for g in gcs:
            g.close()


def test_finite_speed_keeps_pace() -> None:
    base = free_base_port(1)
    with FleetEmulator(Scenario(), n_uavs=1, base_port=base, speed=3600.0) as fleet, Gcs(base) as gcs:
        gcs.wait_heartbeat(3.0)
        w0, s0 = time.monotonic(), fleet.clock.now()
        time.sleep(0.5)
        w1, s1 = time.monotonic(), fleet.clock.now()
        assert (s1 - s0) / (w1 - w0) == pytest.approx(3600.0, rel=0.02)
        t = [m.time_boot_ms for m in gcs.poll() if m.get_type() == "SYSTEM_TIME"]
        s2 = fleet.clock.now()
        assert t and s2 - 600.0 <= max(t) / 1000.0 <= s2 + 0.01  # samples are current (< 0.2 s wall behind)
        st = gcs.recv_type("SYSTEM_TIME")
        assert abs(st.time_unix_usec / 1e6 - (fleet.clock.epoch_unix + st.time_boot_ms / 1000.0)) < 1e-3


def test_client_sees_heartbeats_on_time_from_a_twin_process_at_max_speed() -> None:
    """17 UAVs at --speed max with default streams, the twin in its own process (as MAVSDK or QGC
    would meet it): every vehicle's heartbeats reach this client with gaps under 1.5 s wall."""
    import subprocess
    import sys

    n = 17
    s = Scenario()
    base = free_base_port(n)
    cmd = [sys.executable, "-m", "uav_twin", "twin", "--uavs", str(n), "--base-port", str(base)]
    cmd += ["--speed", "max", "--start-paused"]
    gcs = [Gcs(base + i, target=i + 1) for i in range(n)]
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        for i, g in enumerate(gcs):
            g.wait_heartbeat(15.0)
            sched = [0] * (3 + i % 3) + [1] * 2 + [2] * 8 + [1] * 2 + [0] * 9
            assert g.upload(schedule_mission(s, sched)) == M.MAV_MISSION_ACCEPTED
        sel = selectors.DefaultSelector()
        for i, g in enumerate(gcs):
            assert g.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
            g.sock.setblocking(False)
            sel.register(g.sock, selectors.EVENT_READ, i)
        last = [0.0] * n
        gap = [0.0] * n
        beats = [0] * n
        sim_ms = 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.0:
            for key, _ in sel.select(0.05):
                i = key.data
                for _ in range(256):
                    try:
                        data = key.fileobj.recv(65535)  # type: ignore[union-attr]
                    except BlockingIOError:
                        break
                    now = time.monotonic()
                    j = 0
                    while j + 12 <= len(data) and data[j] == 0xFD:
                        msgid = data[j + 7] | (data[j + 8] << 8) | (data[j + 9] << 16)
                        if msgid == 0:
                            if last[i]:
                                gap[i] = max(gap[i], now - last[i])
                            last[i] = now
                            beats[i] += 1
                        elif msgid == M.MAVLINK_MSG_ID_SYSTEM_TIME and data[j + 1] >= 12:
                            sim_ms = max(sim_ms, int.from_bytes(data[j + 18 : j + 22], "little"))
                        j += data[j + 1] + 12 + (13 if data[j + 2] & 1 else 0)
        wall = time.monotonic() - t0
        assert child.poll() is None, child.stderr.read() if child.stderr else ""
        assert min(beats) >= 4, beats  # 2 Hz for 3 s
        assert max(gap) < 1.5, gap
        assert sim_ms / 1000.0 / wall > 720, f"only {sim_ms / 1000.0 / wall:.0f}x"
    finally:
        child.terminate()
        child.wait(10)
        for g in gcs:
            g.close()
