"""``uav-twin run`` / ``replay`` on bad input: one clear line, exit 2, no traceback, nothing half-written."""

from __future__ import annotations

import json
import socket
import subprocess
import sys

import pytest

from support import free_base_port
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.mcaplog import LogReader
from uav_twin.twin.emulator.fleet import FleetEmulator


def cli(*args: str, timeout: float = 90) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "uav_twin", *args], capture_output=True, text=True, timeout=timeout
    )


def one_line_error(r: subprocess.CompletedProcess, *words: str, status: int = 2) -> str:
    """One line naming the problem, exit ``status`` (2: bad input; 3: a link or vehicle failed)."""
    assert r.returncode == status, (r.returncode, r.stdout, r.stderr)
    err = r.stderr.strip()
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err
    return err


@pytest.fixture()
def plan_file(tmp_path):
    p = tmp_path / "plan.json"
    demo_plan([[1, 0, 0], [0, 1, 0]], spread_m=50.0).save(p)
    return p


def test_missing_plan(tmp_path):
    out = tmp_path / "x.mcap"
    one_line_error(cli("run", "--plan", str(tmp_path / "nope.json"), "--out", str(out)), "not found")
    assert not out.exists() and not (tmp_path / "summary.json").exists()


def test_malformed_plan(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    one_line_error(cli("run", "--plan", str(bad), "--out", str(tmp_path / "x.mcap")), "not valid JSON")
    doc = json.loads(json.dumps(demo_plan([[1]]).to_dict()))
    doc["schedule"] = [[7]]
    bad.write_text(json.dumps(doc))
    one_line_error(cli("run", "--plan", str(bad), "--out", str(tmp_path / "x.mcap")), "schedule")
    assert not list(tmp_path.glob("*.mcap"))


def test_bad_flags(plan_file, tmp_path):
    one_line_error(cli("run", "--plan", str(plan_file), "--speed", "fast"), "--speed")
    one_line_error(cli("run", "--plan", str(plan_file), "--out", str(tmp_path / "x.txt")), ".mcap")
    one_line_error(cli("run", "--plan", str(plan_file), "--connect", "tcp://1.2.3.4:5"), "--connect")
    one_line_error(
        cli("run", "--plan", str(plan_file), "--signing-key", str(tmp_path / "no.key")), "signing key"
    )


def test_fleet_mismatch_with_connect(plan_file, tmp_path):
    out = tmp_path / "x.mcap"
    err = one_line_error(
        cli(
            "run",
            "--plan",
            str(plan_file),
            "--out",
            str(out),
            "--connect",
            f"udpin://127.0.0.1:{free_base_port(1)}",
        ),
        "3 UAVs",
    )
    assert "1 vehicles" in err
    assert not out.exists()


def test_port_in_use(plan_file, tmp_path):
    base = free_base_port(3)
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", base + 1))
    try:
        out = tmp_path / "x.mcap"
        one_line_error(
            cli("run", "--plan", str(plan_file), "--out", str(out), "--base-port", str(base)),
            "already in use",
        )
        assert not (tmp_path / "summary.json").exists()
    finally:
        blocker.close()


def test_vehicle_never_answers(tmp_path):
    plan = tmp_path / "p1.json"
    demo_plan([[1]]).save(plan)
    base = free_base_port(1)
    out = tmp_path / "x.mcap"
    one_line_error(
        cli(
            "run",
            "--plan",
            str(plan),
            "--out",
            str(out),
            "--timeout",
            "1",
            "--connect",
            f"udpin://127.0.0.1:{base}",
        ),
        "never answered",
        status=3,  # a vehicle that does not answer is a link failure, not bad input
    )
    assert not (tmp_path / "summary.json").exists()
    rd = LogReader(out)  # closed and readable, with the error as an event
    list(rd.records())
    assert rd.complete and "plan" in rd.metadata


def test_a_vehicle_that_is_neither_px4_nor_ardupilot(tmp_path):
    """A vehicle whose HEARTBEAT names another autopilot: one line naming it, exit 2."""
    import socket
    import threading

    from pymavlink.dialects.v20 import common as mavlink

    plan = tmp_path / "p1.json"
    demo_plan([[1]]).save(plan)
    base = free_base_port(1)
    stop = threading.Event()

    def vehicle() -> None:  # a generic MAVLink autopilot that only says hello
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        hb = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, mavlink.MAV_STATE_STANDBY, 3
        )
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            while not stop.wait(0.2):
                s.sendto(hb.pack(mav), ("127.0.0.1", base))

    th = threading.Thread(target=vehicle, daemon=True)
    th.start()
    try:
        r = cli(
            "run",
            "--plan",
            str(plan),
            "--out",
            str(tmp_path / "x.mcap"),
            "--connect",
            f"udpin://127.0.0.1:{base}",
        )
    finally:
        stop.set()
        th.join(5)
    one_line_error(r, "MAV_AUTOPILOT_GENERIC", "PX4 and ArduPilot")
    assert not (tmp_path / "summary.json").exists()


def test_vehicles_that_are_not_the_plans_fleet(plan_file, tmp_path):
    plan = demo_plan([[1, 0, 0], [0, 1, 0]], spread_m=50.0)
    other = plan.scenario.override(**{"site.home_spacing_m": 200.0})
    base = free_base_port(3)
    out = tmp_path / "x.mcap"
    with FleetEmulator(other, n_uavs=3, base_port=base, speed=None, start_paused=True):
        urls = [f"udpin://127.0.0.1:{base + i}" for i in range(3)]
        err = one_line_error(
            cli("run", "--plan", str(plan_file), "--out", str(out), "--connect", *urls), "does not fit"
        )
    assert "vehicle 1" in err
    assert not (tmp_path / "summary.json").exists()
    rd = LogReader(out)
    list(rd.records())
    assert rd.complete


def test_run_then_replay_through_the_cli(tmp_path):
    plan = tmp_path / "p.json"
    demo_plan([[1, 0], [2, 1]], spread_m=40.0).save(plan)
    out = tmp_path / "day.mcap"
    r = cli(
        "run",
        "--plan",
        str(plan),
        "--out",
        str(out),
        "--speed",
        "max",
        "--base-port",
        str(free_base_port(2)),
        "--no-progress",
    )
    assert r.returncode == 0, r.stderr
    assert "objective" in r.stdout and (tmp_path / "summary.json").is_file()
    r = cli("replay", str(out), "--out", str(tmp_path / "rep"))
    assert r.returncode == 0, r.stderr
    assert "equals the live summary" in r.stdout
    assert {p.name for p in (tmp_path / "rep").iterdir()} >= {
        "summary.json",
        "battery.png",
        "levels.png",
        "serving.png",
        "harvest.png",
    }


def test_replay_bad_input(tmp_path):
    one_line_error(cli("replay", str(tmp_path / "none.mcap")), "not found")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello world, not an mcap")
    one_line_error(cli("replay", str(junk)), "not an MCAP")


def test_vehicles_whose_battery_is_not_the_plans(plan_file, tmp_path):
    plan = demo_plan([[1, 0, 0], [0, 1, 0]], spread_m=50.0)
    other = plan.scenario.override(**{"battery.initial_wh": 400.0})
    base = free_base_port(3)
    with FleetEmulator(other, n_uavs=3, base_port=base, speed=None, start_paused=True):
        urls = [f"udpin://127.0.0.1:{base + i}" for i in range(3)]
        err = one_line_error(
            cli("run", "--plan", str(plan_file), "--out", str(tmp_path / "x.mcap"), "--connect", *urls),
            "does not fit",
        )
    assert "400.0 Wh" in err
