"""`uav-twin run --sitl ardupilot|px4 --sitl-dir TREE` flies a short window of a 2-UAV plan end to end on
real SITL autopilots started from stock build trees (an ArduPilot checkout, a PX4-Autopilot checkout;
MCAP read back, every item reached, the vehicles' own energy beside the model's); a SIGKILLed executor
leaves no SITL process behind; `--attach` resumes against SITL vehicles that run on (`uav-twin sitl`);
bad input is one line, exit 2."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest
from mcap.reader import make_reader

from support import (
    alive,
    child_pids,
    env_without_sitl_dir,
    free_base_port,
    log_events,
    sigkill,
    sitl_build_or_skip,
    sitl_nice,
    stock_tree,
    uav_twin_argv,
)
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.plan import load_plan
from uav_twin.missions.summary import day_epoch_ns
from uav_twin.tools.replay import comparable, replay_log

pytestmark = pytest.mark.sitl  # flies a SITL build: the sitl group of tests/conftest.py

# uav0 takes off at 01:00 to serve; uav1 charges from 00:00 (its state at 01:00: at the charging level)
SCHED = [[0, 2], [1, 2], [1, 1], [0, 0]]
LEVELS = {"levels.serve": 30.0, "levels.charge": 60.0}
WINDOW = {"ardupilot": "1-1:03", "px4": "1-1:02"}
AUTOPILOT_ID = {"ardupilot": 3, "px4": 12}


def _plan(tmp_path):
    p = tmp_path / "plan.json"
    demo_plan(SCHED, spread_m=40.0, **LEVELS).save(p)
    return p


def _topics(path):
    seen: dict[str, list] = {}
    with open(path, "rb") as f:
        for _sch, ch, msg in make_reader(f).iter_messages():
            seen.setdefault(ch.topic, []).append(msg)
    return seen


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_run_sitl_flies_a_window_end_to_end(tmp_path, autopilot):
    tree = stock_tree(tmp_path, autopilot)
    plan, out = _plan(tmp_path), tmp_path / "day.mcap"
    argv = uav_twin_argv(
        "run",
        "--plan",
        str(plan),
        "--out",
        str(out),
        "--sitl",
        autopilot,
        "--sitl-dir",
        str(tree),
        "--sitl-nice",
        str(sitl_nice(autopilot)),
    )
    r = subprocess.run(
        [*argv, "--hours", WINDOW[autopilot], "--no-progress"],
        capture_output=True,
        text=True,
        timeout=400,
        env=env_without_sitl_dir(),  # the tree, and nothing else, is the build
    )
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    run, tot = s["run"], s["totals"]
    assert run["autopilots"] == [autopilot] * 2 and run["window"]["first_hour"] == 1
    assert tot["items_missed"] == 0 and tot["schedule_followed"]
    assert s["uavs"][0]["items_reached"] == s["uavs"][0]["items"] >= 3  # wait, take off, go serve
    assert s["window_start"]["levels"] == s["window_start"]["levels_planned"] == [0, 2]  # the state at 01:00
    for name, asked, read in run["params"][0]:
        assert read == pytest.approx(asked, abs=1e-4), name
    topics = _topics(out)
    hb = json.loads(topics["/uav0/mavlink/HEARTBEAT"][-1].data)
    assert hb["autopilot"] == AUTOPILOT_ID[autopilot]
    shadow = [json.loads(m.data)["battery_wh"] for m in topics["/uav1/twin/battery"]]
    assert shadow[0] > shadow[-1] > 0  # uav1 hovers at the charging level: the shadow battery drains
    timing = s["uavs"][0]["timing"]
    assert timing and all(reached >= hour * 3600.0 - 1.0 for _k, hour, _e, reached in timing)  # not early
    _check_energy(s, topics, autopilot, plan)
    assert comparable(replay_log(out).summary) == comparable(s)  # replay recomputes the live summary


def _check_energy(s: dict, topics: dict, autopilot: str, plan) -> None:
    """The summary's ``energy`` block: the vehicle's own measurement beside the shadow's model.
    ArduCopter's motor model is not the paper's 5 kg UAV: measured, not the model's, but sane; PX4
    SIH's battery drains by time and reports a constant -1 A: nothing measured."""
    for u in s["energy"]["uavs"]:
        v, m = u["vehicle_wh"], u["model_wh"]
        assert m is not None and m > 0, u
        if autopilot == "px4":
            assert v is None, u
        else:
            assert v is not None and v != pytest.approx(m, rel=0.02) and 0.3 * m < v < 4.0 * m, u
    msgs = topics["/uav1/twin/battery"]  # uav1 hovers all window
    rec = [json.loads(m.data) for m in msgs]
    assert rec and all(d["stands_in"] for d in rec)
    if autopilot == "ardupilot":
        # the summary counts the window's records: the last one logged by its end (a busy host
        # logs more after it, while the run winds down)
        end_ns = day_epoch_ns(load_plan(plan)) + round(s["run"]["window"]["end_s"] * 1e9)
        last = [d for m, d in zip(msgs, rec, strict=True) if m.log_time <= end_ns][-1]
        assert last["vehicle_w"] > 50
        assert last["vehicle_wh"] == pytest.approx(s["energy"]["uavs"][1]["vehicle_wh"], abs=1e-3)


@pytest.mark.slow
def test_sigkilled_executor_leaves_no_sitl_process(tmp_path):
    sitl_build_or_skip("ardupilot")
    plan, out = _plan(tmp_path), tmp_path / "day.mcap"
    argv = uav_twin_argv(
        "run",
        "--plan",
        str(plan),
        "--out",
        str(out),
        "--sitl",
        "ardupilot",
        "--hours",
        "1-2",
        "--sitl-nice",
        "7",
    )
    proc = subprocess.Popen(
        [*argv, "--no-progress", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    try:
        end = time.monotonic() + 60
        kids: list[int] = []
        while time.monotonic() < end and len(kids) < 2:
            kids = child_pids(proc.pid)
            time.sleep(0.2)
        assert len(kids) == 2, "the executor did not start its two SITL vehicles"
        assert [os.getpriority(os.PRIO_PROCESS, k) for k in kids] == [7, 7]  # --sitl-nice
        time.sleep(2.0)
        sigkill(proc)
        end = time.monotonic() + 10
        while time.monotonic() < end and any(alive(k) for k in kids):
            time.sleep(0.1)
        assert not any(alive(k) for k in kids), "a SITL vehicle outlived the executor"
    finally:
        if proc.poll() is None:
            sigkill(proc)


@pytest.mark.slow
def test_attach_resumes_against_running_sitl_vehicles(tmp_path):
    sitl_build_or_skip("ardupilot")
    plan = _plan(tmp_path)
    hours = "1-1:05"
    fleet = subprocess.Popen(
        uav_twin_argv(
            "sitl",
            "--autopilot",
            "ardupilot",
            "--plan",
            str(plan),
            "--hours",
            hours,
            "--base-port",
            str(free_base_port(2)),
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = ""
        while not line.startswith("uav-twin run --connect"):
            line = fleet.stdout.readline()
            assert line, fleet.stderr.read()
        urls = line.split("--connect", 1)[1].split()
        base = uav_twin_argv(
            "run", "--plan", str(plan), "--connect", *urls, "--hours", hours, "--no-progress"
        )
        first = subprocess.Popen(
            [*base, "--out", str(tmp_path / "a.mcap")], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        end = time.monotonic() + 90
        while time.monotonic() < end and "mission started on every UAV" not in log_events(
            tmp_path / "a.mcap"
        ):
            time.sleep(0.5)
        sigkill(first)
        r = subprocess.run(
            [*base, "--attach", "--out", str(tmp_path / "b.mcap")],
            capture_output=True,
            text=True,
            timeout=200,
        )
        assert r.returncode == 0, r.stderr[-3000:]
        s = json.loads((tmp_path / "summary.json").read_text())
        assert s["run"]["attached"] and s["totals"]["items_missed"] == 0
        attached = [e for e in log_events(tmp_path / "b.mcap") if e.startswith("attached")]
        assert attached == ["attached: 2 UAV(s) hold their mission, 0 re-uploaded"], log_events(
            tmp_path / "b.mcap"
        )
    finally:
        fleet.send_signal(signal.SIGTERM)
        fleet.wait(20)


def test_sitl_bad_input_is_one_line(tmp_path):
    plan = _plan(tmp_path)
    cases = [
        (["--sitl", "px4", "--sitl-dir", str(tmp_path / "nowhere")], "no such folder"),
        (["--sitl", "ardupilot", "--hours", "3-2"], "--hours"),
        (["--sitl", "ardupilot", "--hours", "1-9"], "--hours"),
    ]
    broken = tmp_path / "broken" / "arducopter"
    broken.mkdir(parents=True)
    (broken / "run.sh").write_text("#!/bin/sh\necho 'arducopter: cannot start'\nexit 1\n")
    (broken / "run.sh").chmod(0o755)
    cases.append((["--sitl", "ardupilot", "--sitl-dir", str(broken.parent), "--timeout", "3"], "exited"))
    for flags, words in cases:
        r = subprocess.run(
            uav_twin_argv("run", "--plan", str(plan), "--out", str(tmp_path / "x.mcap"), *flags),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 2, (flags, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0] and "Traceback" not in r.stderr, (flags, r.stderr)
    assert not (tmp_path / "summary.json").exists()
