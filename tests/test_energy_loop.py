"""The vehicle's own battery in the loop: the summary's ``energy`` block lists per UAV the consumption the
vehicle measured over the flown window beside the energy model's over the same trajectory; the deviation
watch warns once per UAV when they part; ``run --energy-model FILE`` judges the flight by another
scenario's airframe (the plan stays); a bad FILE is one line, exit 2, nothing written.  The SITL
vehicles' own measurement (ArduCopter's, and PX4 SIH's that measures nothing) is checked by the window
tests/test_sitl_run.py flies."""

from __future__ import annotations

import json
import subprocess

import pytest

from support import free_base_port, log_events, run_argv
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.mcaplog import LogReader
from uav_twin.tools.replay import comparable, replay_log
from uav_twin.twin.model import physics
from uav_twin.twin.model.scenario import Scenario, save_scenario

# uav0 takes off at 01:00 to serve; uav1 hovers at the charging level from 00:00
SCHED = [[0, 2], [1, 2], [1, 1], [0, 0]]
LEVELS = {"levels.serve": 30.0, "levels.charge": 60.0}


def _plan(tmp_path):
    p = tmp_path / "plan.json"
    demo_plan(SCHED, spread_m=40.0, **LEVELS).save(p)
    return p


def _battery_topic(path, uav: int) -> list[dict]:
    reader = LogReader(path)
    return [
        json.loads(data)
        for cid, _t, data in reader.records()
        if reader.channels[cid][0] == f"/uav{uav}/twin/battery"
    ]


def _energy_warnings(path) -> list[str]:
    return [e for e in log_events(path) if "the energy model" in e]


@pytest.mark.slow
def test_the_twin_reports_both_and_a_heavy_energy_model_is_warned_once_per_uav(tmp_path):
    plan = _plan(tmp_path)
    flags = ("--speed", "max", "--hours", "1-1:20", "--base-port", str(free_base_port(2)))
    r = subprocess.run(
        run_argv(plan, tmp_path / "a" / "day.mcap", *flags), capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr[-3000:]
    en = json.loads((tmp_path / "a" / "summary.json").read_text())["energy"]
    hover_wh = float(physics.hover_power(Scenario())) / 3.0  # 20 min of hovering
    for u in en["uavs"]:  # the twin flies the plan's model: what it measured is the model's
        assert u["vehicle_wh"] == pytest.approx(u["model_wh"]) == pytest.approx(hover_wh, rel=0.03)
    assert not _energy_warnings(tmp_path / "a" / "day.mcap")
    assert not _battery_topic(tmp_path / "a" / "day.mcap", 0)  # its own battery: no shadow

    heavy = tmp_path / "heavy.toml"  # twice the weight: Eq. 2's hover power grows as W^1.5
    save_scenario(Scenario().override(**{"airframe.weight_n": 98.0}), heavy)
    out = tmp_path / "b" / "day.mcap"
    r = subprocess.run(
        run_argv(plan, out, *flags, "--energy-model", str(heavy)), capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr[-3000:]  # the plan stays: flown as planned
    s = json.loads((tmp_path / "b" / "summary.json").read_text())
    heavy_wh = float(physics.hover_power(Scenario().override(**{"airframe.weight_n": 98.0}))) / 3.0
    for u in s["energy"]["uavs"]:
        assert u["vehicle_wh"] == pytest.approx(hover_wh, rel=0.03)  # the twin's own battery
        assert u["model_wh"] == pytest.approx(heavy_wh, rel=0.03)  # the heavy airframe's shadow
        assert u["off_pct"] < -50
    assert s["totals"]["battery_within_1pct"]  # the battery of record is still the twin's
    warned = _energy_warnings(out)
    assert sorted(w.split(":")[0] for w in warned) == ["uav0", "uav1"], warned  # once per UAV
    rec = _battery_topic(out, 1)
    assert rec and all(not d["stands_in"] for d in rec)
    assert rec[-1]["model_wh"] == pytest.approx(heavy_wh, rel=0.03) and rec[-1]["vehicle_wh"] > 0
    assert comparable(replay_log(out).summary) == comparable(s)  # replay recomputes the live summary


@pytest.mark.parametrize(
    "content, why", [(None, "scenario file not found"), ("airframe = [", "not valid TOML")]
)
def test_a_bad_energy_model_is_one_line_exit_2_and_nothing_written(tmp_path, content, why):
    model = tmp_path / "model.toml"
    if content is not None:
        model.write_text(content)
    out = tmp_path / "runs" / "day.mcap"
    r = subprocess.run(
        run_argv(_plan(tmp_path), out, "--speed", "max", "--energy-model", str(model)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--energy-model" in lines[0] and why in lines[0], r.stderr
    assert not (tmp_path / "runs").exists()


def test_the_meter_reads_the_best_counter_from_the_window_start_on():
    from uav_twin.missions.shadow import EnergyMeter

    m = EnergyMeter(t0_s=3600.0, t1_s=7200.0)
    assert m.source is None and m.used_wh != m.used_wh  # NaN: nothing measured yet
    sys_status = {"voltage_battery": 12600, "current_battery": 2800}  # 12.6 V x 28 A = 352.8 W
    for t in (3000.0, 3600.0, 3960.0):  # before the window: not counted
        m.sys_status(t, sys_status)
    assert m.source == "sys_status" and m.used_wh == pytest.approx(352.8 * 0.1)
    assert m.power_w == pytest.approx(352.8)
    bat = {"voltages": [12600] + [65535] * 9, "current_battery": 2800, "current_consumed": -1}
    m.battery_status(3700.0, {**bat, "energy_consumed": 3600})  # hJ: 100 Wh since boot
    m.battery_status(3960.0, {**bat, "energy_consumed": 4860})  # 135 Wh
    assert m.source == "energy_consumed" and m.used_wh == pytest.approx(35.0)  # the better counter
    m.battery_status(8000.0, {**bat, "energy_consumed": 9000})  # after the window: not counted
    assert m.used_wh == pytest.approx(35.0)
    m.named_value(3700.0, "E_USED", 10.0)
    m.named_value(3800.0, "E_USED", 12.5)
    assert m.source == "E_USED" and m.used_wh == pytest.approx(2.5)  # the twin's own: the best


def test_replanning_starts_from_the_battery_the_vehicle_measured():
    from uav_twin.missions.summary import DaySummary

    plan = demo_plan(SCHED, spread_m=40.0, **LEVELS)
    day = DaySummary(plan, first_hour=1)
    rec = {"battery_wh": 500.0, "harvest_wh": 0.0, "used_wh": 0.0, "power_w": 0.0, "stands_in": True}
    epoch = day.epoch_ns
    for t, batt, model, vehicle in ((3600.0, 500.0, 0.0, 0.0), (7200.0, 300.0, 200.0, 300.0)):
        d = {**rec, "battery_wh": batt, "used_wh": model, "model_wh": model, "vehicle_wh": vehicle}
        for uav in (0, 1):
            day.feed(uav, epoch + round(t * 1e9), "TWIN_BATTERY", {**d, "stands_in": uav == 0})
    # uav0's shadow stands in for its battery: 100 Wh more measured than modelled is 100 Wh less in it;
    # uav1 reports its own battery (its shadow only judges the energy): none of it stands in
    assert day.batt[0].at_b[2] == 300.0 and day.measured_battery_at(2)[0] == pytest.approx(200.0)
    assert day.energy_wh(0) == (300.0, 200.0) and day.energy_wh(1) == (300.0, 200.0)
    assert day.measured_battery_at(2)[1] != day.measured_battery_at(2)[1]  # uav1's own: none fed here
