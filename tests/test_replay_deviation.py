"""``uav-twin replay`` re-derives the live executor's deviation block: every logged forecast re-run
from its own inputs (the schedule then in force included), the state of boundary-triggered records
against the log's battery at that hour; a tampered record is reported, one line each."""

from __future__ import annotations

import copy
import json
import subprocess

import pytest

from support import free_base_port, run_argv, run_replay_cli
from uav_twin.missions.demo import demo_plan
from uav_twin.tools.replay import check_deviation, format_summary, replay_log

CLOUDY = [[0, 0]] * 8 + [[2, 1], [2, 2], [1, 2]]  # 2 UAVs, 11 h: charging under --cloud 8-11=0.2
REPLAN = [[1, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]  # uav0 serves 2 h: with half a battery it cannot


def _run(d, sched, *flags):
    plan = d / "p.json"
    demo_plan(sched, spread_m=40.0, **{"service.p_min": 0.3}).save(plan)
    out = d / "day.mcap"
    base = free_base_port(len(sched[0]))
    proc = subprocess.run(
        run_argv(plan, out, "--base-port", str(base), "--speed", "max", "--quiet", *flags),
        capture_output=True,
        text=True,
        timeout=90,
        cwd=d,
    )
    assert proc.returncode in (0, 1) and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def cloudy(tmp_path_factory):
    """Boundary-triggered deviations (a cloud layer), one re-plan adopted, a later forecast under it."""
    out = _run(tmp_path_factory.mktemp("cloudy"), CLOUDY, "--cloud", "8-11=0.2", "--replan")
    rep = replay_log(out)
    dev = rep.live_summary["deviation"]
    assert (
        len(dev["forecasts"]) >= 2
        and dev["forecasts"][0]["trigger"].startswith("battery at ")
        and dev["forecasts"][0]["underway"]
    )
    assert dev["forecasts"][0]["replanned"] and len(dev["replans"]) == 1
    return out, rep


def test_deviation_block_is_reproduced_from_the_log(cloudy, tmp_path):
    out, rep = cloudy
    chk = rep.deviation_check
    n = len(rep.live_summary["deviation"]["forecasts"])
    assert chk is not None and chk.ok, chk.mismatches
    assert chk.forecasts == n and chk.replan_forecasts == 1
    assert chk.states == 2 * n  # every boundary record, both UAVs: the log holds BATT_WH at each hour
    assert rep.summary["deviation_check"]["ok"] and rep.summary["deviation_check"]["mismatches"] == []
    r = run_replay_cli(out, tmp_path / "o")
    assert r.returncode == 0, r.stderr
    assert f"deviation check: {n} forecast(s) and 1 re-plan forecast(s) re-derived" in r.stdout
    assert f"{2 * n} boundary battery value(s) against the log: ok" in r.stdout
    written = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert written["deviation_check"]["ok"]


def test_a_tampered_deviation_block_is_reported(cloudy):
    _out, rep = cloudy
    dev = rep.live_summary["deviation"]

    def check(edit):
        d = copy.deepcopy(dev)
        edit(d)
        return check_deviation(rep.plan, rep.day, d)

    def bump_objective(d):
        d["forecasts"][1]["forecast"]["objective"] += 1.0

    def bump_state(d):
        d["forecasts"][0]["state_wh"][1] += 2.0

    def bump_end(d):
        d["replans"][0]["forecast"]["battery_end_wh"][0] -= 0.5

    def drop_violation(d):
        d["forecasts"][0]["forecast"]["c32_violations"] = []

    def other_replan(d):  # a later forecast re-run under another schedule than the one re-planned
        d["replans"][0]["schedule"] = [[0, 0]]

    c = check(bump_objective)
    assert len(c.mismatches) == 1 and "forecast 1" in c.mismatches[0] and "objective" in c.mismatches[0]
    c = check(bump_state)
    assert any("uav1 state" in m and "the log's battery at 09:00" in m for m in c.mismatches), c.mismatches
    c = check(bump_end)
    assert c.mismatches == [c.mismatches[0]] and "re-plan 0" in c.mismatches[0] and "uav0" in c.mismatches[0]
    c = check(drop_violation)
    assert len(c.mismatches) == 1 and "c32_violations [] logged, [9] re-derived" in c.mismatches[0]
    c = check(other_replan)
    assert not c.ok and any(m.startswith("forecast 1") for m in c.mismatches)
    c = check(lambda d: d["replans"].clear())
    assert any("no re-plan 0 in the block" in m for m in c.mismatches)
    # printed as the CLI prints it
    s = dict(rep.summary, deviation_check=check(bump_objective).to_dict())
    text = format_summary(s)
    assert "1 MISMATCH(ES)" in text and "\n  forecast 1" in text


def test_fault_triggered_forecasts_are_reproduced(tmp_path):
    out = _run(tmp_path, REPLAN, "--fault", "uav=0,at=00:30,battery=0.5", "--replan")
    rep = replay_log(out)
    dev = rep.live_summary["deviation"]
    assert "uav0 capacity now 300 Wh" in dev["forecasts"][0]["trigger"]
    assert dev["forecasts"][0]["underway"] is False
    chk = rep.deviation_check
    assert chk.ok, chk.mismatches
    assert chk.forecasts == len(dev["forecasts"]) and chk.replan_forecasts == len(dev["replans"]) == 1
    d = copy.deepcopy(dev)
    d["forecasts"][0]["failed"][0] = True  # as if uav0's battery had failed: it would stay on the ground
    assert not check_deviation(rep.plan, rep.day, d).ok
