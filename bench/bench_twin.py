"""Benchmark: the twin flying a full day for N UAVs (default 17) with default streams.

Runs ``uav-twin twin --speed max --start-paused --exit-at-day-end`` as a child process,
uploads one hourly mission per vehicle (serve in the morning and evening, charge at midday,
ground at night) from raw UDP ground stations, starts them, and then only *counts* what
arrives (frames walked by their MAVLink 2 headers, heartbeats timed per vehicle).

Prints: simulated seconds per wall second, MAVLink frames (and datagrams) per second sent,
the child's CPU use, the worst wall-clock gap between two heartbeats of one vehicle (target:
< 1.0 s, the twin sends at 2 Hz; MAVSDK drops a vehicle after 3.0 s) and the loss at the
receiver.  Usage::

    .venv/bin/python bench/bench_twin.py [--uavs 17] [--speed max] [--base-port 40000]
"""

from __future__ import annotations

import argparse
import os
import re
import selectors
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' support module

from pymavlink.dialects.v20 import common as M  # noqa: E402, N812

from support import BENCH_PORTS, DAY_PARAMS, Gcs, free_base_port, schedule_mission  # noqa: E402
from uav_twin.twin.model.scenario import Scenario  # noqa: E402


def schedule_for(i: int, hours: int = 24) -> list[int]:
    k = i % 3
    sched = [0] * (4 + k) + [1] * 2 + [2] * (10 - k) + [1] * 2
    sched += [0] * (hours - len(sched))
    return sched[:hours]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--uavs", type=int, default=17)
    ap.add_argument("--speed", default="max")
    ap.add_argument("--base-port", type=int, default=0, help="default: a free one from 40000")
    args = ap.parse_args()
    n = args.uavs
    s = Scenario()
    day_s = s.fleet.n_hours * 3600.0
    base = args.base_port or free_base_port(n, ports=BENCH_PORTS)
    cmd = [
        sys.executable, "-m", "uav_twin", "twin", "--uavs", str(n), "--base-port", str(base),
        "--speed", args.speed, "--start-paused", "--exit-at-day-end",
    ]  # fmt: skip
    gcs = [Gcs(base + i, target=i + 1) for i in range(n)]
    child = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for g in gcs:
            g.wait_heartbeat(15.0)
        for i, g in enumerate(gcs):
            ack = g.upload(schedule_mission(s, schedule_for(i, s.fleet.n_hours)))
            assert ack == M.MAV_MISSION_ACCEPTED, ack
            for name, value in DAY_PARAMS.items():  # no preflight auto-disarm in the first ground wait
                assert g.set_param(name, value) == value
        sel = selectors.DefaultSelector()
        for i, g in enumerate(gcs):
            g.sock.setblocking(False)
            sel.register(g.sock, selectors.EVENT_READ, i)
        frames = datagrams = 0
        hb_last = [0.0] * n
        hb_gap = [0.0] * n
        sim_seen = 0.0
        t0 = time.monotonic()
        for g in gcs:  # the first MISSION_START resumes the shared clock
            g.sock.sendto(
                M.MAVLink_command_long_message(
                    g.target, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0
                ).pack(g.mav),
                g.addr,
            )
        quiet = 0
        while quiet < 3:  # until the twin exited and its last datagrams are read
            if child.poll() is not None:
                quiet += 1
            if child.poll() is not None and quiet == 1:
                t_exit = time.monotonic()
            for key, _ in sel.select(0.2):
                i = key.data
                sock = key.fileobj
                while True:
                    try:
                        data = sock.recv(65535)  # type: ignore[union-attr]
                    except BlockingIOError:
                        break
                    datagrams += 1
                    now = time.monotonic()
                    j, ln = 0, len(data)
                    while j + 12 <= ln and data[j] == 0xFD:
                        plen = data[j + 1]
                        msgid = data[j + 7] | (data[j + 8] << 8) | (data[j + 9] << 16)
                        if msgid == 0:
                            if hb_last[i]:
                                hb_gap[i] = max(hb_gap[i], now - hb_last[i])
                            hb_last[i] = now
                        elif msgid == 33 and plen >= 4:
                            tb = int.from_bytes(data[j + 10 : j + 14], "little")
                            sim_seen = max(sim_seen, tb / 1000.0)
                        frames += 1
                        j += plen + 12 + (13 if data[j + 2] & 1 else 0)
        wall = t_exit - t0
        _pid, _status, ru = os.wait4(child.pid, 0) if child.returncode is None else (0, 0, None)
        out = child.stdout.read() if child.stdout else ""
        err = child.stderr.read() if child.stderr else ""
    finally:
        if child.poll() is None:
            child.terminate()
        for g in gcs:
            g.close()
    m = re.search(r"(\d+) MAVLink frames sent, worst heartbeat gap ([\d.]+) s", out)
    sent = int(m.group(1)) if m else float("nan")
    cpu = (ru.ru_utime + ru.ru_stime) if ru else float("nan")
    try:
        import resource

        r = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = r.ru_utime + r.ru_stime if ru is None else cpu
    except Exception:  # pragma: no cover
        pass
    print(
        f"uav-twin twin bench: {n} UAVs, speed {args.speed}, {s.fleet.n_hours} h day, {os.cpu_count()} CPUs"
    )
    print(f"  wall time for the day        {wall:8.1f} s   (target < 60 s at --speed max)")
    print(f"  simulated s per wall s       {day_s / wall:8.0f} x   (target >= 1440 x)")
    print(f"  MAVLink frames sent          {sent:8.0f}     ({sent / wall:,.0f} frames/s, twin's own count)")
    frames += sum(g.rx_frames for g in gcs)  # read while uploading the missions
    print(f"  frames / datagrams received  {frames:8d} / {datagrams}  (loss {1 - frames / sent:.3%})")
    print(f"  twin CPU                     {cpu:8.1f} s   ({100 * cpu / wall:.0f} % of one core)")
    late = sum(g > 1.0 for g in hb_gap)
    print(f"  worst heartbeat gap (client) {max(hb_gap):8.2f} s   ({late} vehicles with a gap > 1.0 s)")
    print(f"  last simulated time seen     {sim_seen / 3600:8.2f} h")
    if err.strip():
        print("  twin stderr:", err.strip().splitlines()[-1])
    fast_enough = wall < 60 or args.speed != "max"  # the 60 s target is for --speed max
    return 0 if late == 0 and fast_enough else 1


if __name__ == "__main__":
    sys.exit(main())
