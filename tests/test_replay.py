"""``uav-twin replay``: summary from the log alone, truncated logs, plots, Foxglove streaming."""

from __future__ import annotations

import dataclasses
import shutil
import socket
import subprocess
import sys
import time

import pytest

from support import free_base_port, run_argv, run_replay_cli, sigkill, wait_for_size
from uav_twin.missions.config import HEADLESS, RunConfig
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.executor import run_plan
from uav_twin.tools.replay import comparable, replay_log, serve, write_plots


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    plan = demo_plan([[1, 0], [1, 2], [0, 1]], spread_m=50.0)
    res = run_plan(
        plan,
        d / "day.mcap",
        RunConfig.headless(free_base_port(2), output=dataclasses.replace(HEADLESS, flush_every_s=0.05)),
    )
    return res


def test_replay_equals_live_and_plots(log, tmp_path):
    rep = replay_log(log.log_path)
    assert comparable(rep.summary) == comparable(log.summary)
    files = write_plots(rep, tmp_path)
    assert sorted(f.name for f in files) == ["battery.png", "harvest.png", "levels.png", "serving.png"]
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 5000


def test_truncated_log_replays_to_its_last_whole_chunk(log, tmp_path):
    data = log.log_path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    rep = replay_log(cut)
    assert rep.truncated
    full = replay_log(log.log_path)
    assert 0 < rep.messages < full.messages
    # the hours it holds completely are measured as in the full log
    done = [h for h in rep.summary["hours"] if h["battery_wh"][0] is not None]
    assert done and all(h == full.summary["hours"][h["hour"]] for h in done[:-1])
    r = run_replay_cli(cut, tmp_path / "o")
    assert r.returncode == 0, r.stderr
    assert "truncated" in r.stderr and "warning" in r.stderr
    assert (tmp_path / "o" / "summary.json").is_file()


def test_replay_of_a_log_cut_inside_the_header(log, tmp_path):
    cut = tmp_path / "tiny.mcap"
    shutil.copyfile(log.log_path, cut)
    with open(cut, "r+b") as fh:
        fh.truncate(40)
    r = subprocess.run(
        [sys.executable, "-m", "uav_twin", "replay", str(cut)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2 and "no plan" in r.stderr and "Traceback" not in r.stderr


def test_serve_streams_over_the_foxglove_websocket(log):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    import threading

    out = {}

    def run():
        try:
            out["n"] = serve(log.log_path, speed=1e9, port=port, max_wall_s=5.0)
        except Exception as err:  # surfaced by the assert below
            out["err"] = repr(err)

    th = threading.Thread(target=run)
    th.start()
    deadline = time.monotonic() + 5
    connected = False
    while time.monotonic() < deadline and not connected:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            connected = True
        except OSError:
            time.sleep(0.05)
    th.join(30)
    assert "err" not in out, out
    assert connected
    assert out["n"] > 1000


def test_a_killed_run_leaves_a_log_that_replays(tmp_path):
    from uav_twin.missions.mcaplog import LogReader

    plan = tmp_path / "p.json"
    demo_plan([[1, 0], [1, 1], [0, 2], [2, 1]], spread_m=40.0).save(plan)
    out = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        run_argv(plan, out, "--speed", "1800", "--base-port", str(free_base_port(2)), "--quiet"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        wait_for_size(out, 200_000, 30)  # wait until the day runs (the log grows past its header)
        time.sleep(1.5)
    finally:
        sigkill(proc)
    assert not (tmp_path / "summary.json").exists()
    rd = LogReader(out)
    n = sum(1 for _ in rd.records())
    assert not rd.complete and n > 1000
    rep = replay_log(out)
    assert rep.truncated and rep.messages == n
    done = [h for h in rep.summary["hours"] if None not in h["battery_wh"]]
    assert all(h["levels"] == h["levels_planned"] for h in done)


def test_foxglove_layout_points_at_topics_the_log_has(log):
    import json
    import re
    from pathlib import Path

    from uav_twin.tools.replay import foxglove_layout

    rep = replay_log(log.log_path)
    text = foxglove_layout(2)
    topics = set(re.findall(r'"(/[A-Za-z0-9_/]+)', text))  # a message path's topic ends at { or .
    # the energy shadow's topic is in logs of real autopilots only (the twin reports its own battery)
    shadow = {f"/uav{i}/twin/battery" for i in range(2)}
    assert topics - shadow and topics - shadow <= set(rep.topics), topics - shadow - set(rep.topics)
    assert shadow <= topics
    shipped = json.loads((Path(__file__).resolve().parents[1] / "tools" / "foxglove_layout.json").read_text())
    assert shipped["content"]["type"] == "split"
