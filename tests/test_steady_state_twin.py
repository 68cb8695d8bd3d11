"""A steady-state plan flown on the twin two days running: day 2 starts from day 1's measured end."""

from __future__ import annotations

import json
import subprocess

import numpy as np

from support import run_argv, uav_twin_argv
from uav_twin.missions.plan import load_plan
from uav_twin.policies.common.synthetic import synthetic_mapping
from uav_twin.twin.model.evaluate import steady_state_problems

NIGHT = (1, 1, 1, 1) + (0,) * 20  # one UAV serves in each of hours 0-3


def _fly(plan_path, out, tmp_path) -> dict:
    r = subprocess.run(
        run_argv(plan_path, out, "--speed", "max"), capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads((tmp_path / "summary.json").read_text())


def test_steady_state_day_flown_twice_ends_at_least_as_full(tmp_path):
    mp = tmp_path / "night.json"
    synthetic_mapping(4, NIGHT).save(mp)
    day1 = tmp_path / "day1.json"
    flags = ("--policy", "exact", "--periodic", "--uavs", "2", "--bin-wh", "5")
    argv = uav_twin_argv("plan", *flags, "--mapping", str(mp), "--out", str(day1))
    assert subprocess.run(argv, capture_output=True, text=True, timeout=300).returncode == 0
    plan = load_plan(day1)
    s1 = _fly(day1, tmp_path / "day1.mcap", tmp_path)
    end1 = [u["battery_end_wh"] for u in s1["uavs"]]
    assert s1["totals"]["service_ok_hours"] == s1["totals"]["sustainable_hours"] == 24
    assert not steady_state_problems(plan.start_batteries(), end1, np.zeros(2))  # measured, not predicted

    day2 = tmp_path / "day2.json"
    plan.next_day(end1).save(day2)
    s2 = _fly(day2, tmp_path / "day2.mcap", tmp_path)
    end2 = [u["battery_end_wh"] for u in s2["uavs"]]
    assert s2["totals"]["service_ok_hours"] == s2["totals"]["sustainable_hours"] == 24
    # the invariant that lets the day be flown forever: started at least as full as the plan's start
    # (day 1's end dominates it), the day ends at least as full as the plan's start again
    assert not steady_state_problems(plan.start_batteries(), end2, np.zeros(2))
