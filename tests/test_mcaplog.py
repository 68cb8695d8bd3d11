"""The MCAP flight log (missions.mcaplog): schemas, read-back, truncation, SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import jsonschema
import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import common as mavlink

from uav_twin.missions.mcaplog import (
    FRAME_TRANSFORM,
    LOCATION_FIX,
    LOG,
    SCENE_UPDATE,
    LogReader,
    McapLog,
    mavlink_schema,
    scene_entity,
)

T0 = 1_782_000_000_000_000_000


def _msgs():
    return [
        mavlink.MAVLink_global_position_int_message(
            1000, 395070000, -847452000, 590000, 300000, 1, 2, 3, 9000
        ),
        mavlink.MAVLink_named_value_float_message(1000, b"batt_wh", 512.25),
        mavlink.MAVLink_battery_status_message(0, 0, 0, 2500, [15000] + [65535] * 9, -1, -1, -1, 85),
        mavlink.MAVLink_attitude_message(1000, 0.0, 0.0, float("nan"), 0.0, 0.0, 0.0),
        mavlink.MAVLink_heartbeat_message(2, 12, 157, (4 << 16) | (4 << 24), 4, 3),
    ]


def test_roundtrip_every_kind(tmp_path):
    path = tmp_path / "a.mcap"
    with McapLog(path) as log:
        log.metadata("plan", {"json": "{}"})
        log.attach("plan.json", "application/json", b"{}", T0)
        logged = [log.mavlink(1, m, T0 + k) for k, m in enumerate(_msgs())]
        log.location(1, 39.5, -84.7, 590.0, T0 + 10)
        log.transform("site", "uav1", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), T0 + 11)
        log.scene([scene_entity(1, (1.0, 2.0, 300.0), 1, 400.0, "uav1 serve", T0 + 12)], T0 + 12)
        log.event(3, "a warning", T0 + 13)
    assert logged[1]["name"] == "batt_wh" and logged[1]["value"] == 512.25
    assert logged[3]["yaw"] is None  # NaN logged as null (valid JSON)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 9
        topics = {c.topic for c in summary.channels.values()}
        assert {"/uav1/mavlink/GLOBAL_POSITION_INT", "/uav1/location", "/tf", "/scene", "/events"} <= topics
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["plan"]["json"] == "{}"
        assert [a.name for a in reader.iter_attachments()] == ["plan.json"]
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            data = json.loads(message.data)
            jsonschema.validate(data, json.loads(schema.data))
            assert message.log_time >= T0
    by_name = {
        "foxglove.LocationFix": LOCATION_FIX,
        "foxglove.FrameTransform": FRAME_TRANSFORM,
        "foxglove.Log": LOG,
        "foxglove.SceneUpdate": SCENE_UPDATE,
    }
    for s in by_name.values():
        jsonschema.Draft202012Validator.check_schema(s)


def test_mavlink_schema_types():
    s = mavlink_schema(mavlink.MAVLink_battery_status_message)
    assert s["title"] == "mavlink.BATTERY_STATUS"
    assert s["properties"]["voltages"] == {
        "type": "array",
        "items": {"type": "integer"},
        "maxItems": 10,
        "description": "mV",
    }
    assert s["properties"]["voltages_ext"]["maxItems"] == 4
    assert mavlink_schema(mavlink.MAVLink_named_value_float_message)["properties"]["name"]["type"] == "string"


def _write_many(path, n=20000, flush_every=2000):
    log = McapLog(path, chunk_size=64 * 1024, flush_every_s=1e9)
    m = _msgs()[0]
    for k in range(n):
        log.mavlink(k % 3, m, T0 + k * 1_000_000)
        if k % flush_every == flush_every - 1:
            log.flush()
    return log


def test_truncated_log_reads_to_its_last_whole_chunk(tmp_path):
    path = tmp_path / "full.mcap"
    _write_many(path).close()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    full = LogReader(path)
    n_full = sum(1 for _ in full.records())
    assert full.complete and full.truncated is None and n_full == 20000
    part = LogReader(cut)
    times = [t for _, t, _ in part.records()]
    assert not part.complete and part.truncated
    assert 0 < len(times) < n_full
    assert times == sorted(times) and times[0] == T0  # a prefix of the day


def test_sigkilled_writer_leaves_a_readable_file(tmp_path):
    path = tmp_path / "killed.mcap"
    code = textwrap.dedent(
        f"""
        import sys, time
        sys.path.insert(0, {os.getcwd()!r})
        from pymavlink.dialects.v20 import common as mavlink
        from uav_twin.missions.mcaplog import McapLog
        log = McapLog({str(path)!r}, flush_every_s=0.05)
        m = mavlink.MAVLink_named_value_float_message(0, b"batt_wh", 1.0)
        k = 0
        while True:
            log.mavlink(0, m, {T0} + k)
            k += 1
            if k == 3000:
                print("ready", flush=True)
            if k % 100 == 0:
                time.sleep(0.001)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.5)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    rd = LogReader(path)
    n = sum(1 for _ in rd.records())
    assert not rd.complete and rd.truncated
    assert n >= 2000  # everything up to the last flushed chunk (flushes every 50 ms)


@pytest.mark.parametrize("level", [0, 1, 2, 3])
def test_scene_entity_valid(level):
    e = scene_entity(0, (1.0, 2.0, 3.0), level if level < 3 else -1, 400.0, "x", T0)
    jsonschema.validate({"deletions": [], "entities": [e]}, SCENE_UPDATE)
    assert (len(e["cylinders"]) == 1) == (level == 1)
