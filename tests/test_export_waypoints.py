"""``uav-twin export --waypoints``: QGC WPL 110 files, line for line the dialect's missions; loaded with
MAVProxy's ``wp load`` into the twin of each personality, the vehicle holds exactly those missions
(downloaded with pymavlink); bad input is one line, exit 2, nothing written."""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import pytest
import test_export_qgc
from pymavlink import mavutil, mavwp
from test_twin_mavproxy import _read_until

from support import (
    MAVPROXY,
    free_base_port,
    sitl_build_or_skip,
    start_mavproxy,
    stop_mavproxy,
    twin_argv,
)
from uav_twin.cli import main
from uav_twin.missions.dialects import ARDUPILOT, PX4, uav_mission
from uav_twin.missions.gcs.mission import item_from_msg
from uav_twin.missions.items import MAV_FRAME_MISSION, MissionItem
from uav_twin.missions.sitl import SitlFleet
from uav_twin.missions.waypoints import waypoint_line, waypoints_text

#: the plan of the QGroundControl export's tests (four UAVs, one on the ground all day), and its file
plan, plan_file = test_export_qgc.plan, test_export_qgc.plan_file
DIALECTS = test_export_qgc.DIALECTS


def _export(plan_file, *flags: str) -> int:
    return main(["export", *flags, str(plan_file)])


def _as_mavproxy_sends(path: Path) -> list[MissionItem]:
    """The MISSION_ITEM_INTs MAVProxy sends for a file: pymavlink's loader reads it, MAVProxy's
    ``wp_to_mission_item_int`` turns degrees into degE7 by truncation (``int(deg * 1e7)``)."""
    loader = mavwp.MAVWPLoader()
    loader.load(str(path))
    out = []
    for w in (loader.wp(k) for k in range(loader.count())):
        e7 = w.frame != MAV_FRAME_MISSION
        w.x, w.y = (int(w.x * 1e7), int(w.y * 1e7)) if e7 else (int(w.x), int(w.y))
        out.append(item_from_msg(w))
    return out


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_files_are_the_dialect_missions_line_for_line(plan, plan_file, tmp_path, capsys, autopilot):
    out = tmp_path / "wp"
    assert _export(plan_file, "--waypoints", str(out), "--autopilot", autopilot) == 0
    lines = capsys.readouterr().out.splitlines()
    assert sorted(p.name for p in out.iterdir()) == [f"uav{i}.waypoints" for i in range(plan.n_uavs)]
    assert lines[-1].startswith(f"export: {plan.n_uavs} QGC WPL 110 waypoint files ({autopilot}, hours 0-4)")
    dialect = DIALECTS[autopilot]
    for uav in range(plan.n_uavs):
        path = out / f"uav{uav}.waypoints"
        mission = uav_mission(plan, uav, dialect)
        assert lines[uav] == f"uav{uav}: {len(mission)} items -> {path}"
        text = path.read_text()
        assert text.splitlines()[0] == "QGC WPL 110" and text.count("\n") == len(mission) + 1
        assert all(len(line.split("\t")) == 12 for line in text.splitlines()[1:])
        sent = _as_mavproxy_sends(path)
        # what MAVProxy sends is the upload of `uav-twin run`, bit for bit but for the float frames
        assert len(sent) == len(mission)
        assert [it.key() for it in sent] == [_stored(it).key() for it in mission]
        assert [it.current for it in sent] == [it.current for it in mission]
        if autopilot == "ardupilot" and mission:
            assert sent[0].seq == 0 and sent[0].x == mission[0].x  # seq 0: the home slot, as uploaded
    assert (out / "uav3.waypoints").read_text() == "QGC WPL 110\n"  # on the ground all day


def test_positions_survive_truncating_and_rounding_readers():
    for x in (473_977_419, -353_632_621, 1, -1, 0, 1_799_999_999, -1_799_999_999, 395_070_001):
        item = MissionItem(seq=0, command=16, x=x, y=-x, z=30.0)
        lat, lon = (float(v) * 1e7 for v in waypoint_line(item).split("\t")[8:10])
        assert int(lat) == round(lat) == x and int(lon) == round(lon) == -x
    delay = MissionItem(seq=3, command=93, param1=float("nan"), frame=MAV_FRAME_MISSION)
    assert waypoint_line(delay).split("\t") == [
        "3",
        "0",
        "2",
        "93",
        "nan",
        "0.0",
        "0.0",
        "0.0",
        "0",
        "0",
        "0.0",
        "1",
    ]
    assert waypoints_text([]) == "QGC WPL 110\n"


def test_both_formats_at_once(plan, plan_file, tmp_path, capsys):
    qgc, wp = tmp_path / "qgc", tmp_path / "wp"
    assert _export(plan_file, "--qgc", str(qgc), "--waypoints", str(wp), "--hours", "1-3") == 0
    out = capsys.readouterr().out.splitlines()
    assert sum(line.startswith("export: ") for line in out) == 2
    assert sorted(p.name for p in qgc.iterdir()) == [f"uav{i}.plan" for i in range(plan.n_uavs)]
    mission = uav_mission(plan, 1, PX4, 1, 3)
    assert [it.key() for it in _as_mavproxy_sends(wp / "uav1.waypoints")] == [
        _stored(it).key() for it in mission
    ]


def _stored(item: MissionItem) -> MissionItem:
    """``item`` in the frame a waypoint file stores: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (6) as 3."""
    return dataclasses.replace(item, frame=3) if item.frame == 6 else item


@pytest.mark.parametrize(
    ("setup", "needle"),
    [
        ("missing", "plan file not found"),
        ("not-a-plan", "unknown format"),
        ("dir-is-file", "is a file, not a folder"),
        ("cannot-make", "cannot write there"),
        ("in-the-way", "cannot write there"),
        ("neither", "give --qgc DIR and / or --waypoints DIR"),
    ],
)
def test_bad_input_one_line_exit_2_nothing_written(plan_file, tmp_path, capsys, setup, needle):
    src = {"missing": tmp_path / "none.json", "not-a-plan": tmp_path / "mapping.json"}.get(setup, plan_file)
    if setup == "not-a-plan":
        src.write_text('{"format": "uav-twin-mapping", "hours": []}')
    out = tmp_path / "wp"
    if setup == "dir-is-file":
        out.write_text("not a folder")
    if setup == "cannot-make":
        out = Path("/proc/uav-twin-export/wp")  # /proc takes no new folders, even from root
    if setup == "in-the-way":
        (out / "uav2.waypoints").mkdir(parents=True)  # uav0 and uav1 could be written, uav2 not
    qgc = tmp_path / "qgc"
    flags = [] if setup == "neither" else ["--waypoints", str(out), "--qgc", str(qgc)]
    assert _export(src, *flags) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert needle in err and len(err.splitlines()) == 1 and captured.out == "", err
    assert not qgc.exists()
    if setup == "dir-is-file":
        assert out.read_text() == "not a folder"
    elif setup == "in-the-way":
        assert [p.name for p in out.iterdir()] == ["uav2.waypoints"]
    else:
        assert not out.exists()


def _download(port: int, wall_s: float = 30.0) -> list[MissionItem]:
    """The vehicle's mission, by pymavlink: MISSION_REQUEST_LIST, MISSION_REQUEST_INT per item
    (asked again when an answer is slow), MISSION_ACK."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254, source_component=190)
    try:
        assert conn.wait_heartbeat(timeout=wall_s) is not None
        count = None
        for _ in range(10):
            conn.mav.mission_request_list_send(1, 1)
            count = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=3)
            if count is not None:
                break
        assert count is not None, "no MISSION_COUNT"
        items: list[MissionItem] = []
        while len(items) < count.count:
            conn.mav.mission_request_int_send(1, 1, len(items))
            m = conn.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=3)
            if m is not None and m.seq == len(items):
                items.append(item_from_msg(m))
        conn.mav.mission_ack_send(1, 1, 0)
        return items
    finally:
        conn.close()


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed (pip install MAVProxy)")
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavproxy_wp_load_puts_the_mission_on_the_vehicle(plan, plan_file, tmp_path, autopilot):
    wp = tmp_path / "wp"
    assert _export(plan_file, "--waypoints", str(wp), "--autopilot", autopilot) == 0
    dialect = DIALECTS[autopilot]
    mission = uav_mission(plan, 1, dialect)
    base = free_base_port(1)
    scenario = tmp_path / "scenario.toml"
    scenario.write_text("")
    twin = subprocess.Popen(
        twin_argv(1, base, scenario, "--speed", "10", "--autopilot", autopilot), stdout=subprocess.DEVNULL
    )
    mp = start_mavproxy(f"udpin:127.0.0.1:{base}", tmp_path)
    seen: list[str] = []
    try:
        assert _read_until(mp, "Received", 60.0, seen), "".join(seen)
        for _ in range(10):  # a command typed while MAVProxy is still busy may go unread: type it again
            mp.stdin.write(f"wp load {wp / 'uav1.waypoints'}\n")  # type: ignore[union-attr]
            mp.stdin.flush()  # type: ignore[union-attr]
            if _read_until(mp, "waypoints from", 3.0, seen):
                break
        assert f"Loaded {len(mission)} waypoints from" in seen[-1], "".join(seen)
        assert _read_until(mp, f"Loaded {len(mission)} waypoints in", 30.0, seen), "".join(seen)
        _read_until(mp, "never", 1.0, seen)  # the vehicle's MISSION_ACK on the way
    finally:
        stop_mavproxy(mp)
    try:
        held = _download(base)
        assert len(held) == len(mission)
        assert dialect.first_difference(mission, held) is None, (mission, held)  # as `run` verifies it
        if autopilot == "px4":  # no home slot: every item as uploaded, frame 3 read back as 6
            assert [it.key() for it in held] == [it.key() for it in mission]
    finally:
        twin.terminate()  # the twin stops at once on SIGTERM
        assert twin.wait(20) == 0


@pytest.mark.sitl
@pytest.mark.slow
@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed (pip install MAVProxy)")
def test_mavproxy_wp_load_into_arducopter_sitl(plan, plan_file, tmp_path):
    """The real autopilot: the ArduPilot file loaded by MAVProxy into ArduCopter SITL is what
    `uav-twin run` would have uploaded, as `run` checks its own uploads."""
    wp = tmp_path / "wp"
    assert _export(plan_file, "--waypoints", str(wp), "--autopilot", "ardupilot") == 0
    mission = uav_mission(plan, 1, ARDUPILOT)
    home = (*(v / 1e7 for v in (mission[0].x, mission[0].y)), plan.origin[2])
    build = sitl_build_or_skip("ardupilot")
    with SitlFleet(build, [home], base_port=free_base_port(1)) as fleet:
        port = fleet.vehicles[0].port
        mp = start_mavproxy(f"udpin:127.0.0.1:{port}", tmp_path)
        seen: list[str] = []
        try:
            assert _read_until(mp, "Received", 120.0, seen), "".join(seen)
            for _ in range(10):
                mp.stdin.write(f"wp load {wp / 'uav1.waypoints'}\n")  # type: ignore[union-attr]
                mp.stdin.flush()  # type: ignore[union-attr]
                if _read_until(mp, "waypoints from", 3.0, seen):
                    break
            assert _read_until(mp, f"Loaded {len(mission)} waypoints in", 60.0, seen), "".join(seen)
            _read_until(mp, "never", 2.0, seen)  # the vehicle's MISSION_ACK on the way
        finally:
            stop_mavproxy(mp)
        held = _download(port, wall_s=60.0)
    assert len(held) == len(mission)
    assert ARDUPILOT.first_difference(mission, held) is None, (mission, held)
