"""End to end: a 3-UAV, 4-hour plan flown on the real twin (FleetEmulator) over loopback UDP."""

from __future__ import annotations

import json

import jsonschema
import pytest
from mcap.reader import make_reader

from support import free_base_port
from uav_twin.missions.config import RunConfig
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.executor import run_plan
from uav_twin.missions.mcaplog import LOCATION_FIX, LOG, SCENE_UPDATE
from uav_twin.missions.summary import day_epoch_ns
from uav_twin.tools.replay import comparable, replay_log

# ground 0, serve 1, charge 2; positions within 60 m of home keep level flights short
SCHEDULE = [
    [1, 0, 0],
    [1, 1, 0],
    [0, 1, 2],
    [0, 0, 1],
]


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    out = tmp_path_factory.mktemp("e2e") / "day.mcap"
    plan = demo_plan(SCHEDULE, spread_m=60.0)
    res = run_plan(plan, out, RunConfig.headless(free_base_port(3)))
    return plan, res


def test_every_vehicle_follows_its_schedule(flown):
    plan, res = flown
    t = res.summary["totals"]
    assert t["schedule_followed"], [h["levels"] for h in res.summary["hours"]]
    for h in res.summary["hours"]:
        assert h["levels"] == list(plan.schedule[h["hour"]])
        assert h["n_serving"] == sum(1 for a in plan.schedule[h["hour"]] if a == 1)
    assert t["items_missed"] == 0 and t["items_late"] == 0
    assert t["served_users"] == pytest.approx(t["served_users_predicted"])


def test_measured_battery_matches_the_prediction_within_1pct(flown):
    plan, res = flown
    cap = plan.scenario.battery.capacity_wh
    pred = plan.predicted["battery_wh"]
    for h in res.summary["hours"]:
        for i, b in enumerate(h["battery_wh"]):
            assert abs(b - pred[h["hour"]][i]) <= 0.01 * cap, (h["hour"], i, b, pred[h["hour"]][i])
    assert all(u["within_1pct"] for u in res.summary["uavs"])
    assert res.summary["totals"]["battery_within_1pct"]


def test_nothing_was_lost_on_the_way(flown):
    _, res = flown
    run = res.summary["run"]
    assert run["bad_frames"] == 0
    assert run["mavlink_messages"] == run["twin_frames_sent"]  # backpressure: no UDP drops at speed max


def test_the_log_holds_every_topic(flown):
    plan, res = flown
    with open(res.log_path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name for a in reader.iter_attachments()}
    for i in range(plan.n_uavs):
        for m in (
            "HEARTBEAT",
            "SYS_STATUS",
            "BATTERY_STATUS",
            "GLOBAL_POSITION_INT",
            "ATTITUDE",
            "EXTENDED_SYS_STATE",
            "HOME_POSITION",
            "SYSTEM_TIME",
            "MISSION_CURRENT",
            "MISSION_ITEM_REACHED",
            "NAMED_VALUE_FLOAT",
            "MISSION_REQUEST_INT",
            "MISSION_ACK",
            "MISSION_COUNT",
            "MISSION_ITEM_INT",
            "COMMAND_ACK",
        ):
            assert f"/uav{i}/mavlink/{m}" in topics
        assert f"/uav{i}/location" in topics
    assert {"/scene", "/tf", "/events"} <= topics
    assert {"plan", "scenario", "run", "summary"} <= set(meta)
    assert {"plan.json", "scenario.json"} <= attachments
    assert json.loads(meta["plan"]["json"])["schedule"] == [list(r) for r in plan.schedule]
    # log_time is the simulated UTC of the day
    epoch = day_epoch_ns(plan)
    st = summary.statistics
    assert epoch <= st.message_start_time < epoch + 60e9
    assert epoch + plan.n_hours * 3600e9 <= st.message_end_time < epoch + (plan.n_hours * 3600 + 120) * 1e9


def test_foxglove_messages_match_their_schemas(flown):
    _, res = flown
    seen = set()
    schemas = {"/uav0/location": LOCATION_FIX, "/scene": SCENE_UPDATE, "/events": LOG}
    with open(res.log_path, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages(topics=list(schemas)):
            if channel.topic in seen and channel.topic != "/events":
                continue
            seen.add(channel.topic)
            data = json.loads(message.data)
            jsonschema.validate(data, schemas[channel.topic])
            jsonschema.validate(data, json.loads(schema.data))
    assert seen == set(schemas)


def test_replay_summary_equals_the_live_one(flown):
    _, res = flown
    rep = replay_log(res.log_path)
    assert rep.truncated is None
    assert comparable(rep.summary) == comparable(res.summary)
    on_disk = json.loads(res.summary_path.read_text())
    assert comparable(on_disk) == comparable(res.summary)
    assert comparable(rep.live_summary) == comparable(rep.summary)
