"""A flown window is judged on its own hours: the README's ``uav-twin run --hours 9-10`` on the bundled
plan prints no warning, its summary counts the window's hour against the plan's objective over the
same hour, starts where the plan is at 09:00, and replays to the same summary."""

from __future__ import annotations

import json
import subprocess

import pytest

from support import free_base_port, run_replay_cli, uav_twin_argv
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.mcaplog import LogReader
from uav_twin.missions.summary import DaySummary
from uav_twin.twin.model.evaluate import hour_objective


@pytest.mark.slow
def test_the_readme_window_prints_no_warning_and_is_judged_on_its_hours(tmp_path):
    out = tmp_path / "day.mcap"
    argv = uav_twin_argv(
        "run",
        "--hours",
        "9-10",
        "--speed",
        "max",
        "--out",
        str(out),
        "--no-progress",
        "--base-port",
        str(free_base_port(17)),
    )
    r = subprocess.run(
        [*argv, "--base-port", str(free_base_port(17))], capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stderr[-3000:]
    # no deviation is reported (a heartbeat silence is the link's wall-clock state: a busy host makes it)
    warnings = [w for w in r.stderr.splitlines() if w.startswith("warning:")]
    assert not [w for w in warnings if "silent for" not in w and "heartbeat back" not in w], warnings
    s = json.loads((tmp_path / "summary.json").read_text())
    tot = s["totals"]
    assert [h["hour"] for h in s["hours"]] == [9] and tot["hours"] == 1
    assert tot["service_ok_hours"] == tot["sustainable_hours"] == 1 and tot["battery_within_1pct"]
    assert "service ok 1/1 h" in r.stdout
    start = s["window_start"]  # where and with what each UAV is at 09:00: the plan's state then
    assert start["hour"] == 9 and start["levels"] == start["levels_planned"]
    cap = 600.0
    assert (
        max(abs(a - b) for a, b in zip(start["battery_wh"], start["battery_wh_predicted"], strict=True))
        < 0.01 * cap
    )
    assert tot["objective"] == pytest.approx(tot["objective_predicted"], rel=1e-3)
    rep = run_replay_cli(out, tmp_path / "replay", timeout=300)
    assert rep.returncode == 0 and "equals the live summary" in rep.stdout, rep.stdout + rep.stderr
    layout = (tmp_path / "day.layout.json").read_text()  # the run's Foxglove layout, beside its log
    assert '"/uav16/location"' in layout and "/twin/battery" not in layout and "/plan/battery" in layout
    reader = LogReader(out)
    views: dict[str, list] = {"/plan/battery": [], "/fleet/serving": []}
    for cid, _t, data in reader.records():
        if reader.channels[cid][0] in views:
            views[reader.channels[cid][0]].append(json.loads(data))
    plan_batt, serving = views["/plan/battery"], views["/fleet/serving"]
    assert [d["hour_end"] for d in plan_batt] == [9, 10]  # the window's start and its hour's end
    assert plan_batt[0]["battery_wh"] == pytest.approx(start["battery_wh_predicted"], abs=1e-3)
    n9 = s["hours"][0]["n_serving_planned"]  # hour 9 served as planned, seen by the serving view
    assert any(d["serving"] == d["planned"] == n9 for d in serving), serving


def test_a_window_summary_counts_only_its_hours():
    """The plan's objective over the window's hours is the objective the window is judged against."""
    plan = demo_plan([[1, 0], [2, 1], [1, 2], [0, 0]], spread_m=50.0)
    day = DaySummary(plan, end_s=3 * 3600.0, first_hour=1)
    s = day.result()
    ev = plan.evaluate()
    assert [h["hour"] for h in s["hours"]] == [1, 2] and s["totals"]["hours"] == 2
    want = hour_objective(
        plan.scenario, ev.served_users[1:3].sum(), ev.harvest_wh[1:3].sum(), ev.consumption_wh[1:3].sum()
    )
    assert s["totals"]["objective_predicted"] == pytest.approx(want, abs=1e-3)
    assert s["window_start"]["hour"] == 1 and s["window_start"]["levels_planned"] == [1, 0]
    whole = DaySummary(plan).result()
    assert len(whole["hours"]) == 4 and "window_start" not in whole
    assert whole["totals"]["objective_predicted"] == pytest.approx(ev.objective, abs=1e-3)
