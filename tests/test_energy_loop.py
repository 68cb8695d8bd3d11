"""The vehicle's own battery in the loop: the summary's ``energy`` block lists per UAV the consumption the
vehicle measured over the flown window beside the energy model's over the same trajectory; the deviation
watch warns once per UAV when they part; ``run --energy-model FILE`` judges the flight by another
scenario's airframe (the plan stays); a bad FILE is one line, exit 2, nothing written."""

from __future__ import annotations

import json
import subprocess

import pytest

from support import free_base_port, log_events, run_argv, sitl_build_or_skip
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


@pytest.mark.slow
def test_ardupilot_sitl_measures_its_own_consumption_beside_the_model(tmp_path):
    sitl_build_or_skip("ardupilot")
    out = tmp_path / "day.mcap"
    argv = run_argv(_plan(tmp_path), out, "--sitl", "ardupilot", "--hours", "1-1:03")
    r = subprocess.run(argv, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    for u in s["energy"]["uavs"]:
        v, m = u["vehicle_wh"], u["model_wh"]
        assert v is not None and m is not None, u  # measured by the vehicle, modelled by the shadow
        # ArduCopter's motor model is not the paper's 5 kg UAV: measured, not the model's, but sane
        assert v != pytest.approx(m, rel=0.02) and 0.3 * m < v < 4.0 * m, u
    rec = _battery_topic(out, 1)  # uav1 hovers at the charging level all window
    assert rec and all(d["stands_in"] for d in rec)
    assert rec[-1]["vehicle_w"] > 50 and rec[-1]["vehicle_wh"] == pytest.approx(
        s["energy"]["uavs"][1]["vehicle_wh"], abs=1e-3
    )
    assert comparable(replay_log(out).summary) == comparable(s)  # replay recomputes the live summary
