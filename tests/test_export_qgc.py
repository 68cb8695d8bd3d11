"""``uav-twin export --qgc``: QGroundControl plan files, item for item the dialect's missions."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from uav_twin.cli import main
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.dialects import ARDUPILOT, PX4, uav_mission
from uav_twin.missions.items import (
    HOME,
    MAV_CMD_NAV_DELAY,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    MissionItem,
    enu_to_latlon_e7,
    home_xy,
)
from uav_twin.missions.qgc import simple_item

SCHED = [
    [1, 0, 2, 0],  # uav3 stays on the ground all day: an empty mission
    [1, 1, 2, 0],
    [0, 1, 1, 0],
    [0, 2, 0, 0],
]
DIALECTS = {"px4": PX4, "ardupilot": ARDUPILOT}


@pytest.fixture(scope="module")
def plan():
    return demo_plan(SCHED, spread_m=120.0)


@pytest.fixture(scope="module")
def plan_file(plan, tmp_path_factory):
    path = tmp_path_factory.mktemp("plan") / "plan.json"
    plan.save(path)
    return path


def check_qgc_loads(doc: dict) -> None:
    """What QGroundControl checks when it opens a plan file (``PlanMasterController::loadFromFile``,
    ``MissionController::_loadJsonMissionFileV2``, ``MissionItem::load``, ``SimpleMissionItem::load``)."""
    assert doc["fileType"] == "Plan" and doc["version"] == 1 and doc["groundStation"] == "QGroundControl"
    assert doc["geoFence"] == {"circles": [], "polygons": [], "version": 2}
    assert doc["rallyPoints"] == {"points": [], "version": 2}
    m = doc["mission"]
    assert m["version"] == 2 and m["vehicleType"] == 2 and m["globalPlanAltitudeMode"] == 1
    for key in ("firmwareType", "cruiseSpeed", "hoverSpeed"):
        assert isinstance(m[key], int | float) and not isinstance(m[key], bool), key
    home = m["plannedHomePosition"]
    assert len(home) == 3 and all(isinstance(v, float) for v in home)
    assert isinstance(m["items"], list)
    for item in m["items"]:
        assert item["type"] == "SimpleItem" and isinstance(item["autoContinue"], bool)
        assert isinstance(item["command"], int) and isinstance(item["frame"], int)
        assert isinstance(item["doJumpId"], int)
        assert len(item["params"]) == 7
        assert all(p is None or isinstance(p, float) for p in item["params"])
        trio = {"AMSLAltAboveTerrain", "Altitude", "AltitudeMode"} & item.keys()
        assert trio in (set(), {"AMSLAltAboveTerrain", "Altitude", "AltitudeMode"})  # all or none


def _export(plan_file, out, *flags: str) -> int:
    return main(["export", "--qgc", str(out), *flags, str(plan_file)])


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_round_trip_item_for_item(plan, plan_file, tmp_path, capsys, autopilot):
    out = tmp_path / "qgc"
    assert _export(plan_file, out, "--autopilot", autopilot) == 0
    lines = capsys.readouterr().out.splitlines()
    assert sorted(p.name for p in out.iterdir()) == [f"uav{i}.plan" for i in range(plan.n_uavs)]
    assert len(lines) == plan.n_uavs + 1 and lines[-1].startswith(f"export: {plan.n_uavs} QGroundControl")
    dialect = DIALECTS[autopilot]
    for uav in range(plan.n_uavs):
        doc = json.loads((out / f"uav{uav}.plan").read_text())
        check_qgc_loads(doc)
        m = doc["mission"]
        assert m["firmwareType"] == {"px4": 12, "ardupilot": 3}[autopilot]
        assert m["cruiseSpeed"] == m["hoverSpeed"] == plan.scenario.airframe.v_lv
        lat, lon = enu_to_latlon_e7(*home_xy(plan.scenario, uav), plan.origin)
        assert m["plannedHomePosition"] == pytest.approx([lat / 1e7, lon / 1e7, plan.origin[2]], abs=1e-9)
        mission = uav_mission(plan, uav, dialect)
        if autopilot == "ardupilot" and mission:
            home = mission[0]  # the home is plannedHomePosition, not an item
            assert home.kind == HOME
            assert m["plannedHomePosition"] == pytest.approx([home.x / 1e7, home.y / 1e7, home.z], abs=1e-4)
            mission = mission[1:]
        assert all(it.kind != HOME for it in mission)
        items = m["items"]
        assert lines[uav] == f"uav{uav}: {len(items)} items -> {out / f'uav{uav}.plan'}"
        assert len(items) == len(mission)
        assert [it["doJumpId"] for it in items] == list(range(1, len(items) + 1))
        for got, want in zip(items, mission, strict=True):
            assert got["command"] == want.command and got["autoContinue"] == bool(want.autocontinue)
            want_frame = 3 if want.frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT else want.frame
            assert got["frame"] == want_frame
            assert got["params"][:4] == list(want.params())
            assert got["params"][4] == pytest.approx(want.x / 1e7, abs=1e-7)
            assert got["params"][5] == pytest.approx(want.y / 1e7, abs=1e-7)
            assert got["params"][6] == want.z
            if want.frame == MAV_FRAME_MISSION:  # no position: QGroundControl writes no altitude
                assert "Altitude" not in got and got["params"][4:6] == [0.0, 0.0]
            else:
                assert got["Altitude"] == want.z and got["AltitudeMode"] == 1
                assert got["AMSLAltAboveTerrain"] is None
    assert json.loads((out / "uav3.plan").read_text())["mission"]["items"] == []  # on the ground all day


def test_hours_window_is_the_dialect_window(plan, plan_file, tmp_path, capsys):
    out = tmp_path / "qgc"
    assert _export(plan_file, out, "--autopilot", "ardupilot", "--hours", "1-3") == 0
    assert "hours 1-3" in capsys.readouterr().out.splitlines()[-1]
    for uav in range(plan.n_uavs):
        mission = [it for it in uav_mission(plan, uav, ARDUPILOT, 1, 3) if it.kind != HOME]
        items = json.loads((out / f"uav{uav}.plan").read_text())["mission"]["items"]
        assert [(it["command"], it["params"][:4]) for it in items] == [
            (w.command, list(w.params())) for w in mission
        ]
    # the window differs from the whole day
    whole = uav_mission(plan, 0, ARDUPILOT)
    assert len(json.loads((out / "uav0.plan").read_text())["mission"]["items"]) != len(whole) - 1


def test_nan_params_are_null_and_frames_are_stored_as_qgc_reads_them():
    nan_item = MissionItem(
        seq=0, command=MAV_CMD_NAV_WAYPOINT, param4=math.nan, x=475_000_000, y=85_000_000, z=30
    )
    d = simple_item(nan_item, 1)
    assert d["params"] == [0.0, 0.0, 0.0, None, 47.5, 8.5, 30.0] and d["frame"] == 3
    json.dumps(d, allow_nan=False)  # no NaN reaches the file
    delay = MissionItem(seq=1, command=MAV_CMD_NAV_DELAY, param1=60.0, param2=-1, frame=MAV_FRAME_MISSION)
    d = simple_item(delay, 2)
    assert d["frame"] == 2 and d["doJumpId"] == 2 and "AltitudeMode" not in d
    assert simple_item(MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=5), 1)["frame"] == 0


@pytest.mark.parametrize(
    ("setup", "flags", "needle"),
    [
        ("missing", (), "plan file not found"),
        ("malformed", (), "not valid JSON"),
        ("dir-is-file", (), "is a file, not a folder"),
        ("ok", ("--hours", "3-2"), "--hours '3-2'"),
        ("ok", ("--hours", "x"), "expected A-B"),
    ],
)
def test_bad_input_one_line_exit_2_nothing_written(plan_file, tmp_path, capsys, setup, flags, needle):
    src = {"missing": tmp_path / "none.json", "malformed": tmp_path / "bad.json"}.get(setup, plan_file)
    if setup == "malformed":
        src.write_text('{"format": ')
    out = tmp_path / "qgc"
    if setup == "dir-is-file":
        out.write_text("not a folder")
    assert _export(src, out, *flags) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert needle in err and len(err.splitlines()) == 1 and captured.out == ""
    if setup == "dir-is-file":
        assert out.read_text() == "not a folder"
    else:
        assert not out.exists()


def test_front_door_unknown_autopilot(plan_file, tmp_path):
    out = tmp_path / "qgc"
    argv = ["export", "--qgc", str(out), "--autopilot", "inav", str(plan_file)]
    r = subprocess.run(
        [sys.executable, "-m", "uav_twin", *argv],
        capture_output=True,
        text=True,
        timeout=60,
    )
    err = r.stderr.strip()
    assert r.returncode == 2 and "invalid choice: 'inav'" in err and len(err.splitlines()) == 1
    assert "Traceback" not in r.stderr and not out.exists()


def test_folder_that_cannot_be_made_is_one_line(plan_file, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert _export(plan_file, blocker / "qgc") == 2  # its parent is a file: mkdir fails
    err = capsys.readouterr().err.strip()
    assert "cannot write there" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
