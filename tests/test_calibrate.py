"""``uav-twin calibrate``: the airframe fitted to flight logs (twin-made, ArduCopter SITL, ULog)."""

from __future__ import annotations

import dataclasses
import json
import os
import random
import struct
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from support import free_base_port, sitl_build_or_skip, uav_twin_argv
from uav_twin.cli import main
from uav_twin.missions.config import RunConfig
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.executor import run_plan
from uav_twin.tools.calib_logs import read_flights
from uav_twin.tools.calibrate import fit_flights, split_phases
from uav_twin.twin.model.scenario import Scenario, load_scenario

#: The airframe the twin flies in the synthetic log (the paper's is 49 N, 0.3 m, 5 W).
TRUE = {"weight_n": 60.0, "rotor_radius": 0.25, "p_static": 60.0}


def _twin_log(path: Path, spread_m: float) -> Path:
    """A twin-made log of the :data:`TRUE` airframe, the window 08:00-15:00: take-off, serving hovers
    with level legs of about ``spread_m`` / v_lv seconds, two hours at the charging level in the sun
    (the battery's power there is net of the harvest), a descent and a landing."""
    fields = {f"airframe.{k}": v for k, v in TRUE.items()}
    fields.update({"battery.capacity_wh": 3000.0, "battery.initial_wh": 3000.0})
    plan = demo_plan([[0]] * 8 + [[1], [1], [2], [2], [1], [1], [0]], spread_m=spread_m, **fields)
    run_plan(plan, path, RunConfig.headless(free_base_port(1), first_hour=8))
    return path


@pytest.fixture(scope="module")
def twin_log(tmp_path_factory) -> Path:
    return _twin_log(tmp_path_factory.mktemp("calib") / "day.mcap", 2000.0)


def _within(values: dict[str, float], rel: float = 0.02) -> None:
    for name, truth in TRUE.items():
        assert values[name] == pytest.approx(truth, rel=rel), name


def test_fit_recovers_the_airframe_and_writes_a_scenario(twin_log, tmp_path, capsys):
    out, png = tmp_path / "fitted.toml", tmp_path / "fit.png"
    assert main(["calibrate", str(twin_log), "--out", str(out), "--json", "--report", str(png)]) == 0
    doc = json.loads(capsys.readouterr().out)
    _within({k.split(".")[1]: v["value"] for k, v in doc["parameters"].items()})
    assert all(v["sigma"] < 0.01 * v["value"] for v in doc["parameters"].values())
    phases = {r["phase"]: r for r in doc["phases"]}
    assert {"climb", "descent", "level", "hover 300 m", "hover 1400 m", "ground"} <= set(phases)
    for name in ("climb", "descent", "level", "hover 300 m", "hover 1400 m"):
        assert abs(phases[name]["residual_w"]) < 1.0, name
    assert phases["climb"]["measured_w"] > phases["hover 300 m"]["measured_w"] > phases["level"]["measured_w"]
    fitted = load_scenario(out)
    _within({k: getattr(fitted.airframe, k) for k in TRUE})
    assert fitted.battery.capacity_wh == pytest.approx(3000.0) and doc["battery"]["source"] == "log"
    assert fitted.airframe.c_d0 == Scenario().airframe.c_d0 and "airframe.c_d0" in doc["fixed"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20000


def test_fit_recovers_the_airframe_from_a_noisy_copy(twin_log):
    rng = np.random.default_rng(0)
    noisy = [
        dataclasses.replace(
            f, power_w=np.where(f.power_w > 0, f.power_w + rng.normal(0, 0.5, f.power_w.size), 0.0)
        )
        for f in read_flights(twin_log)
    ]
    fit = fit_flights(noisy, Scenario())
    _within(fit.values)
    for name, truth in TRUE.items():  # the uncertainty from the Jacobian covers the error
        assert abs(fit.values[name] - truth) < 3.0 * fit.sigma[name], name
    clean = fit_flights(read_flights(twin_log), Scenario())
    assert fit.sigma["p_static"] > 5 * clean.sigma["p_static"]  # the noise shows in the uncertainty


def test_plan_and_size_run_on_a_fitted_scenario(twin_log, tmp_path, capsys):
    out = tmp_path / "fitted.toml"
    assert main(["calibrate", str(twin_log), "--out", str(out)]) == 0
    plan = tmp_path / "plan.json"
    # exit 1: the greedy plan breaks a constraint on the heavier airframe (it says so); still a plan
    assert main(["plan", "--policy", "greedy", "--scenario", str(out), "--out", str(plan)]) in (0, 1)
    doc = json.loads(plan.read_text())
    fitted, paper = load_scenario(out), Scenario()
    assert doc["scenario"]["airframe"] == fitted.to_dict()["airframe"]
    assert doc["scenario"]["solar"] == paper.to_dict()["solar"]  # the solar side stays the scenario's
    capsys.readouterr()
    main(["size", "--scenario", str(out), "--max-uavs", "8", "--json"])
    rows = json.loads(capsys.readouterr().out)["rows"]
    paper_out = tmp_path / "paper.toml"
    from uav_twin.twin.model.scenario import save_scenario

    save_scenario(paper, paper_out)
    main(["size", "--scenario", str(paper_out), "--max-uavs", "8", "--json"])
    paper_rows = json.loads(capsys.readouterr().out)["rows"]
    assert rows and all(r["n_uavs"] <= 8 for r in rows) and rows != paper_rows


def _fails(argv: list[str], capsys, *words: str) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err
    return err


def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys):
    from pymavlink.dialects.v20 import common as mavlink

    from uav_twin.missions.mcaplog import McapLog

    no_batt = tmp_path / "nobatt.mcap"  # a flight's positions, no battery
    with McapLog(no_batt) as log:
        for i in range(50):
            msg = mavlink.MAVLink_global_position_int_message(1000 * i, 0, 0, 0, 1000 * i, 0, 0, -100, 0)
            log.mavlink(0, msg, i * 10**9)
    text = tmp_path / "notes.bin"
    text.write_text("not a log\n")
    out = tmp_path / "fitted.toml"
    _fails(["calibrate", str(no_batt), "--out", str(out)], capsys, "no battery data")
    _fails(["calibrate", str(text), "--out", str(out)], capsys, "not a flight log")
    _fails(["calibrate", str(tmp_path / "absent.mcap"), "--out", str(out)], capsys, "no such log")
    assert not out.exists()


def test_a_missing_phase_names_the_flight_that_adds_it(tmp_path, capsys):
    log = _twin_log(tmp_path / "nolevel.mcap", 0.0)  # no level legs
    out = tmp_path / "fitted.toml"
    _fails(
        ["calibrate", str(log), "--out", str(out)],
        capsys,
        "too little level",
        "level leg",
        "--fix rotor_radius",
    )
    assert not out.exists()
    assert main(["calibrate", str(log), "--out", str(out), "--fix", "rotor_radius"]) == 0
    fitted = load_scenario(out)
    assert fitted.airframe.rotor_radius == Scenario().airframe.rotor_radius
    assert fitted.airframe.weight_n == pytest.approx(TRUE["weight_n"], rel=0.02)


# --------------------------------------------------------------------------- ArduCopter SITL DataFlash
def _fly(port: int) -> None:
    """The flight over MAVLink (GUIDED take-off, a position-target climb, LAND), paced by the
    vehicle's clock (its boot time)."""
    from pymavlink import mavutil

    M = mavutil.mavlink
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    assert m.wait_heartbeat(timeout=60) is not None
    for mid in (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT):
        m.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 2e5, 0, 0, 0, 0, 0)
    state = {"alt": 0.0, "ekf": 0, "armed": False, "boot": 0}

    def pump(until, limit_sim_s: float) -> None:
        start = state["boot"]
        while not until():
            msg = m.recv_match(blocking=True, timeout=5)
            if msg is None:
                continue
            t = msg.get_type()
            if t == "GLOBAL_POSITION_INT":
                state["alt"], state["boot"] = msg.relative_alt / 1e3, msg.time_boot_ms / 1e3
            elif t == "EKF_STATUS_REPORT":
                state["ekf"] = msg.flags
            elif t == "HEARTBEAT" and msg.get_srcComponent() == 1:
                state["armed"] = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            assert state["boot"] - start < limit_sim_s, f"SITL: stuck at {state}"

    ok = M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_POS_HORIZ_ABS | M.EKF_PRED_POS_HORIZ_ABS
    pump(lambda: state["ekf"] & ok == ok and state["boot"] > 45, 120)
    m.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)  # GUIDED
    m.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    pump(lambda: state["armed"], 20)
    m.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 15)
    pump(lambda: state["alt"] > 14.5, 60)
    t_hover = state["boot"]
    pump(lambda: state["boot"] > t_hover + 15, 30)
    m.mav.command_long_send(1, 1, M.MAV_CMD_DO_CHANGE_SPEED, 0, 2, 2.0, -1, 0, 0, 0, 0)
    m.mav.set_position_target_local_ned_send(
        0, 1, 1, M.MAV_FRAME_LOCAL_OFFSET_NED, 0b110111111000, 0, 0, -20, 0, 0, 0, 0, 0, 0, 0, 0
    )
    pump(lambda: state["alt"] > 34.5, 60)
    t_hover = state["boot"]
    pump(lambda: state["boot"] > t_hover + 15, 30)
    m.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 9, 0, 0, 0, 0, 0)  # LAND
    pump(lambda: not state["armed"], 120)
    t_end = state["boot"]
    pump(lambda: state["boot"] > t_end + 3, 30)


def _fly_arducopter(build, work: Path) -> Path:
    """Take off to 15 m, hover, climb to 35 m, hover, land on ArduCopter SITL; its DataFlash log."""
    port = free_base_port(1)
    inst = random.randint(20, 90)
    env = {**os.environ, "SITL_DIR": str(work)}
    run_sh = Path(build.root) / "run.sh"
    if not run_sh.is_file():
        pytest.skip(f"{build.root}: no run.sh (the workspace's SITL bundle layout)")
    proc = subprocess.Popen(
        [str(run_sh), str(port), "20", str(inst)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        _fly(port)
    finally:
        os.killpg(proc.pid, 15)
        proc.wait(timeout=20)
    logs = sorted((work / "logs").glob("*.BIN"), key=lambda p: p.stat().st_size)
    assert logs, f"no DataFlash log under {work / 'logs'}"
    return logs[-1]


@pytest.mark.sitl
def test_phase_split_on_an_arducopter_sitl_dataflash_log(tmp_path, capsys):
    build = sitl_build_or_skip("ardupilot")
    t0 = time.monotonic()
    log = _fly_arducopter(build, tmp_path / "sitl")
    (f,) = read_flights(log)
    ph = split_phases(f)
    names = list(dict.fromkeys(ph.name))
    hovers = sorted(float(n.split()[1]) for n in names if n.startswith("hover"))
    assert {"ground", "climb", "descent"} <= set(names), names
    assert any(abs(h - 15) < 3 for h in hovers) and any(abs(h - 35) < 3 for h in hovers), names
    kinds = np.asarray(ph.kind)
    hover_w = f.power_w[(kinds == "hover") & ph.fit].mean()
    climb_w = f.power_w[(kinds == "climb") & ph.fit].mean()
    assert climb_w > hover_w > 50.0  # ArduCopter's current follows the thrust: climbing costs more
    out = tmp_path / "fitted.toml"
    _fails(["calibrate", str(log), "--out", str(out)], capsys, "too little level")
    assert main(["calibrate", str(log), "--out", str(out), "--fix", "rotor_radius", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["parameters"]["airframe.weight_n"]["value"] > 1.0 and load_scenario(out)
    assert time.monotonic() - t0 < 120


# --------------------------------------------------------------------------- PX4 ULog
def _ulog(path: Path) -> Path:
    """A small ULog (format version 1) written here: battery_status and vehicle_local_position of
    a take-off to 10 m at 2 m/s, a 20 s hover and a 20 s level leg at 5 m/s, 10 Hz."""

    def msg(kind: bytes, body: bytes) -> bytes:
        return struct.pack("<HB", len(body), kind[0]) + body

    out = [b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0)]
    out.append(msg(b"B", bytes(16) + bytes(24)))
    fmts = {
        "battery_status": "uint64_t timestamp;float voltage_v;float current_a",
        "vehicle_local_position": "uint64_t timestamp;float z;float vx;float vy;float vz",
    }
    for name, fields in fmts.items():
        out.append(msg(b"F", f"{name}:{fields};".encode()))
    key = b"float BAT1_CAPACITY"
    out.append(msg(b"P", bytes([len(key)]) + key + struct.pack("<f", 10000.0)))
    for i, name in enumerate(fmts):
        out.append(msg(b"A", struct.pack("<BH", 0, i) + name.encode()))
    for k in range(700):
        t = k / 10.0
        vz = 2.0 if t < 5 else 0.0
        z = min(t, 5.0) * 2.0
        vx = 5.0 if t >= 45 else 0.0
        amps = 0.0 if t < 0.2 else (30.0 if vz else 25.0 if not vx else 20.0)
        ts = struct.pack("<Q", int(1e6 + t * 1e6))
        out.append(msg(b"D", struct.pack("<H", 0) + ts + struct.pack("<ff", 16.0, amps)))
        out.append(msg(b"D", struct.pack("<H", 1) + ts + struct.pack("<ffff", -z, vx, 0.0, -vz)))
    path.write_bytes(b"".join(out))
    return path


def test_ulog_reader_on_a_ulog_written_here(tmp_path):
    pytest.importorskip("pyulog", reason="pyulog (a dependency in pyproject.toml) is not installed")
    (f,) = read_flights(_ulog(tmp_path / "flight.ulg"))
    assert f.capacity_wh == pytest.approx(10.0 * 16.0)
    ph = split_phases(f)
    names = list(dict.fromkeys(ph.name))
    assert names[:4] == ["ground", "climb", "hover 10 m", "level"], names
    kinds = np.asarray(ph.kind)
    assert f.power_w[(kinds == "climb") & ph.fit] == pytest.approx(480.0)
    assert f.power_w[(kinds == "level") & ph.fit] == pytest.approx(320.0)


def test_the_calibration_mission_flown_on_the_twin_fits_its_airframe(tmp_path, capsys):
    from uav_twin.missions.plan import load_plan
    from uav_twin.missions.window import parse_hours
    from uav_twin.twin.model.scenario import save_scenario

    fields = {f"airframe.{k}": v for k, v in TRUE.items()}
    truth = Scenario().override(**fields, **{"battery.capacity_wh": 3000.0, "battery.initial_wh": 3000.0})
    save_scenario(truth, tmp_path / "truth.toml")
    cal = tmp_path / "cal.plan.json"
    argv = ["calibrate", "--mission", "--out", str(cal), "--scenario", str(tmp_path / "truth.toml")]
    assert main(argv) == 0
    hours = capsys.readouterr().out.split("--hours ")[1].split()[0]
    plan = load_plan(cal)
    assert plan.n_uavs == 1 and [r[0] for r in plan.schedule] == [0, 1, 2, 0]
    assert plan.scenario.airframe == truth.airframe and plan.scenario.levels == truth.levels
    first, end_s = parse_hours(hours, plan.n_hours)
    log = tmp_path / "cal.mcap"
    res = run_plan(plan, log, RunConfig.headless(free_base_port(1), first_hour=first, end_s=end_s))
    assert res.summary["totals"]["schedule_followed"] and res.summary["totals"]["items_missed"] == 0
    fitted = tmp_path / "fitted.toml"
    assert main(["calibrate", str(log), "--out", str(fitted)]) == 0
    af = load_scenario(fitted).airframe
    _within({k: getattr(af, k) for k in TRUE})


@pytest.mark.parametrize(
    "argv, why",
    [
        (["--out", "cal.toml"], "expected a plan file name ending .json"),
        (["--out", "cal.json", "some.mcap"], "leave out the LOG files"),
        (["--out", "cal.json", "--scenario", "nope.toml"], "scenario file not found"),
        (["--out", "cal.json", "--fix", "p_static"], "belong to a fit"),
    ],
)
def test_a_bad_calibration_mission_is_one_line_exit_2_and_nothing_written(tmp_path, argv, why):
    r = subprocess.run(
        uav_twin_argv("calibrate", "--mission", *argv),
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=60,
    )
    assert r.returncode == 2 and why in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not list(tmp_path.iterdir())


def test_calibrate_without_logs_says_what_to_give(tmp_path):
    r = subprocess.run(
        uav_twin_argv("calibrate", "--out", "x.toml"),
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=60,
    )
    assert r.returncode == 2 and "--mission" in r.stderr and len(r.stderr.strip().splitlines()) == 1
