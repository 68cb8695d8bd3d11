"""Executor faults, silent vehicles: a vehicle that goes silent is reported and picked up again when it
comes back, without a re-upload."""

from __future__ import annotations

import threading
import time

from support import free_base_port, udpin_urls
from uav_twin.missions.config import HEADLESS, RunConfig
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.executor import run_plan
from uav_twin.tools.replay import replay_log
from uav_twin.twin.emulator.fleet import FleetEmulator


def test_silent_vehicles_are_reported_and_picked_up_again(tmp_path):
    plan = demo_plan([[1, 0], [0, 1], [0, 0]], spread_m=40.0)
    base = free_base_port(2)
    with FleetEmulator(plan.scenario, n_uavs=2, base_port=base, speed=900.0, start_paused=True) as fleet:

        def unplug():
            fleet.wait_until(1800.0, timeout_s=30)  # half past midnight: everything goes quiet for 4.5 s wall
            fleet.set_muted(True)
            time.sleep(4.5)
            fleet.set_muted(False)

        th = threading.Thread(target=unplug, daemon=True)
        th.start()
        res = run_plan(
            plan,
            tmp_path / "day.mcap",
            RunConfig(connect=tuple(udpin_urls(base, 2)), output=HEADLESS),
        )
        th.join(5)
    silent = [w for w in res.warnings if "silent for 3 s" in w]
    assert sorted(w.split(":")[0] for w in silent) == ["uav0", "uav1"]
    rep = replay_log(res.log_path)
    events = [e[2] for e in rep.events]
    assert sum("heartbeat back" in e for e in events) == 2
    # picked up without a second upload: one MISSION_COUNT answer chain only (the first upload's)
    assert rep.topics.get("/uav0/mavlink/MISSION_ACK", 0) == 1
    assert res.summary["totals"]["hours_observed"] == 3
    assert res.summary["hours"][2]["levels"] == [0, 0]  # the day went on to its end
