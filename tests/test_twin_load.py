"""17 UAVs at --speed max for a few wall seconds: every vehicle keeps its heartbeat and flies, and a
finite speed keeps pace with the wall clock.

These tests hold on a busy machine: the margins below are generous and stated.  How fast the twin
runs and how late a heartbeat comes on an idle machine are figures of ``bench/bench_twin.py``."""

from __future__ import annotations

import selectors
import time

from pymavlink.dialects.v20 import common as mavlink

from support import DAY_PARAMS, LINK_LOST_S, Gcs, free_base_port, schedule_mission
from uav_twin.twin.emulator.fleet import FleetEmulator
from uav_twin.twin.model.scenario import Scenario

M = mavlink


def test_seventeen_uavs_max_speed_heartbeats_on_time() -> None:
    n = 17
    s = Scenario()
    base = free_base_port(n)
    gcs = [Gcs(base + i, target=i + 1) for i in range(n)]
    fleet = FleetEmulator(s, n_uavs=n, base_port=base, speed=None, start_paused=True, params=DAY_PARAMS)
    fleet.start()
    try:
        for i, g in enumerate(gcs):
            g.wait_heartbeat(5.0)
            sched = [0] * (1 + i % 3) + [1] * 2 + [2] * 8 + [1] * 2 + [0] * 11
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
        # until every vehicle's day has begun (take-offs at 01:00-03:00), however busy the machine
        while fleet.clock.now() < 4 * 3600.0 and time.monotonic() - t0 < 120.0:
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
        assert sim > wall, "simulated time ran slower than the wall clock at --speed max"
        # 1 Hz heartbeats; a ground station calls a link lost after about 3-5 s of silence
        assert fleet.stats()["heartbeat_max_gap_s"] < LINK_LOST_S
        climbed = [v for v in fleet.vehicles if v.used_wh > 0]
        assert len(climbed) == n, f"{n - len(climbed)} vehicle(s) never flew by {sim / 3600:.1f} h"
    finally:
        fleet.stop()
        for g in gcs:
            g.close()


def test_finite_speed_keeps_pace() -> None:
    base = free_base_port(1)
    with FleetEmulator(Scenario(), n_uavs=1, base_port=base, speed=3600.0) as fleet, Gcs(base) as gcs:
        gcs.wait_heartbeat(3.0)
        # each clock reading is bracketed by two wall readings, so a pause of this thread between
        # them (a busy machine) widens the interval instead of failing the test
        a0, s0, b0 = time.monotonic(), fleet.clock.now(), time.monotonic()
        time.sleep(0.5)
        a1, s1, b1 = time.monotonic(), fleet.clock.now(), time.monotonic()
        assert 3600.0 * (a1 - b0) * 0.999 <= s1 - s0 <= 3600.0 * (b1 - a0) * 1.001
        t = [m.time_boot_ms for m in gcs.poll() if m.get_type() == "SYSTEM_TIME"]
        s2 = fleet.clock.now()
        # samples are current: at most 1 s of wall time (3600 s simulated) behind the clock
        assert t and s2 - 3600.0 <= max(t) / 1000.0 <= s2 + 0.01
        st = gcs.recv_type("SYSTEM_TIME")
        assert abs(st.time_unix_usec / 1e6 - time.time()) < 2.0  # PX4: UTC is the host clock's


def test_client_sees_heartbeats_on_time_from_a_twin_process_at_max_speed() -> None:
    """17 UAVs at --speed max with default streams, the twin in its own process (as MAVSDK or QGC
    would meet it): every vehicle's heartbeats reach this client, none silent for 3 s of wall time."""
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
            for name, value in DAY_PARAMS.items():
                assert g.set_param(name, value) == value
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
        # at least 3 s of wall time and an hour of the day, however busy the machine
        while (time.monotonic() - t0 < 3.0 or sim_ms < 3_600_000) and time.monotonic() - t0 < 120.0:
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
        assert min(beats) >= 2, beats  # 2 Hz for 3 s or more
        assert max(gap) < 3.0, gap
        assert sim_ms >= 3_600_000, f"the day reached only {sim_ms / 1000:.0f} s in {wall:.0f} s of wall time"
    finally:
        child.terminate()
        child.wait(10)
        for g in gcs:
            g.close()
