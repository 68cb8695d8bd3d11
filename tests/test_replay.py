"""``uav-twin replay``: summary from the log alone, truncated logs, plots, Foxglove streaming."""

from __future__ import annotations

import dataclasses
import shutil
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


def _late_foxglove_client(port: int, subprotocol: str, late_s: float) -> dict:
    """A Foxglove WebSocket client (the ``websockets`` library) that connects ``late_s`` after the
    server is up, subscribes to every channel it is advertised and counts the messages that come."""
    import json as _json
    import struct

    from websockets.sync.client import connect

    time.sleep(late_s)
    got = {"channels": 0, "messages": 0, "first_ns": None}
    with connect(
        f"ws://127.0.0.1:{port}", subprotocols=[subprotocol], open_timeout=20, close_timeout=1
    ) as ws:
        got["subprotocol"] = ws.subprotocol
        end = time.monotonic() + 30.0
        while time.monotonic() < end and got["messages"] < 200:
            try:
                msg = ws.recv(timeout=5.0)
            except TimeoutError:
                break
            if isinstance(msg, str):
                doc = _json.loads(msg)
                if doc.get("op") == "advertise":
                    subs = [{"id": k, "channelId": c["id"]} for k, c in enumerate(doc["channels"])]
                    got["channels"] += len(subs)
                    ws.send(_json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif msg[0] == 1:  # MessageData: op, subscription id, log time (ns), payload
                (t_ns,) = struct.unpack_from("<Q", msg, 5)
                got["first_ns"] = t_ns if got["first_ns"] is None else min(got["first_ns"], t_ns)
                got["messages"] += 1
    return got


@pytest.mark.parametrize("subprotocol", ["foxglove.sdk.v1", "foxglove.websocket.v1"])
def test_serve_waits_for_a_late_client_of_either_subprotocol(log, subprotocol):
    """Both names of the Foxglove WebSocket protocol connect; a client that connects a while after the
    server started still gets the day from its first message (playback waits for a subscription)."""
    import threading

    from uav_twin.missions.mcaplog import LogReader

    first_ns = min(t for _, t, _ in LogReader(log.log_path).records())
    ready: dict = {}
    out: dict = {}

    def run():
        try:
            out["n"] = serve(
                log.log_path, speed=2000.0, port=0, max_wall_s=40.0, on_ready=lambda p: ready.update(port=p)
            )
        except Exception as err:  # surfaced by the assert below
            out["err"] = repr(err)

    th = threading.Thread(target=run)
    th.start()
    end = time.monotonic() + 30
    while "port" not in ready:
        assert time.monotonic() < end and "err" not in out, out
        time.sleep(0.05)
    got = _late_foxglove_client(ready["port"], subprotocol, late_s=1.5)
    th.join(60)
    assert "err" not in out, out
    assert got["subprotocol"] == subprotocol and got["channels"] > 5
    assert got["messages"] >= 200 and got["first_ns"] == first_ns  # from the day's start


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


def _layout_topics(text: str) -> set[str]:
    """The topics a layout (JSON) names: a message path's topic ends at { or ."""
    import re

    return set(re.findall(r'"(/[A-Za-z0-9_/]+)', text))


def test_foxglove_layout_names_only_topics_the_log_has(log, tmp_path):
    from uav_twin.cli import main
    from uav_twin.tools.replay import layout_for_log

    rep = replay_log(log.log_path)
    topics = _layout_topics(layout_for_log(log.log_path))
    assert topics and topics <= set(rep.topics), topics - set(rep.topics)
    assert {"/uav0/location", "/uav1/location", "/scene", "/uav1/mavlink/GLOBAL_POSITION_INT"} <= topics
    assert {"/plan/battery", "/fleet/serving"} <= topics  # battery plan vs flown, the serving count
    assert not any(t.endswith("/twin/battery") for t in topics)  # no energy shadow on the twin
    out = tmp_path / "l.json"
    assert main(["layout", str(log.log_path), "--out", str(out)]) == 0
    assert _layout_topics(out.read_text()) == topics


def test_foxglove_layout_for_a_150_uav_log_and_bad_input(tmp_path, capsys):
    """Any fleet: a log of 150 UAVs with positions and shadow batteries only gets a layout of those."""
    import json

    from mcap.writer import Writer

    from uav_twin.cli import main
    from uav_twin.tools.replay import layout_for_log

    path = tmp_path / "big.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("uav", "jsonschema", b"{}")
        for i in range(150):
            for topic in (
                f"/uav{i}/location",
                f"/uav{i}/twin/battery",
                f"/uav{i}/mavlink/GLOBAL_POSITION_INT",
            ):
                cid = w.register_channel(topic, "json", sid)
                w.add_message(cid, log_time=1, publish_time=1, data=json.dumps({}).encode())
        w.finish()
    topics = _layout_topics(layout_for_log(path))
    assert {f"/uav{i}/location" for i in range(150)} <= topics and "/uav149/twin/battery" in topics
    assert "/scene" not in topics and "/events" not in topics and not any("NAMED_VALUE" in t for t in topics)
    assert "/plan/battery" not in topics and "/fleet/serving" not in topics
    bad = tmp_path / "x.mcap"
    bad.write_text("not a log")
    assert main(["layout", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not an MCAP file" in err[0]
    assert not (tmp_path / "x.layout.json").exists()
