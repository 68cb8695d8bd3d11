"""Stock SITL trees: an ArduPilot checkout after ``./waf copter`` and a PX4-Autopilot checkout after
``make px4_sitl`` (built here from the workspace's SITL builds by links), and bare binaries
(``--sitl-bin``), found and started with their own launchers' arguments (tests/test_sitl_run.py flies
a window of a 2-UAV plan from each tree); bad input (a tree without the binary, a binary that is not an
autopilot, nothing named) is one line naming it and the fix, exit 2, nothing started."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from pymavlink import mavutil
from test_sitl_run import AUTOPILOT_ID, _plan

from support import env_without_sitl_dir, free_base_port, stock_tree, uav_twin_argv
from uav_twin.missions.sitl import SITL_ENV, SitlError, find_build
from uav_twin.missions.sitl_builds import AP_BIN, AP_PARAMS, BINARY, PX4_BUILD, launch

pytestmark = pytest.mark.sitl  # flies a SITL build: the sitl group of tests/conftest.py


def test_stock_layouts_are_found_and_started_as_their_launchers_do(tmp_path, monkeypatch):
    ap, px4 = stock_tree(tmp_path, "ardupilot"), stock_tree(tmp_path, "px4")
    monkeypatch.delenv(SITL_ENV)
    b = find_build("ardupilot", ap)
    assert (b.layout, b.binary, b.data) == (BINARY, ap / AP_BIN, ap / AP_PARAMS)
    work = tmp_path / "work"
    start = launch(
        b, port=14551, instance=3, sysid=4, home=(47.5, 8.5, 488.0), speedup=20, start_unix=1e9, work=work
    )
    assert start.argv == [
        str(ap / AP_BIN), "--model", "quad", "--speedup", "20", "-I3", "--sysid", "4", "-w",
        "--defaults", str(ap / AP_PARAMS), "--home", "47.5000000,8.5000000,488.00,0",
        "--serial0", "udpclient:127.0.0.1:14551", "--start-time", "1000000000",
    ]  # fmt: skip
    p = find_build("px4", px4)
    assert (p.layout, p.binary, p.data) == (BINARY, px4 / PX4_BUILD / "bin" / "px4", px4 / PX4_BUILD / "etc")
    assert find_build("px4", px4 / PX4_BUILD) == p  # the build folder itself
    start = launch(
        p, port=14542, instance=2, sysid=3, home=(47.5, 8.5, 488.0), speedup=5, start_unix=None, work=work
    )
    assert start.argv == [str(p.binary), "-d", str(p.data), "-w", str(work / "px4"), "-i", "2"]
    assert start.env == {
        "PX4_SIM_MODEL": "sihsim_quadx", "PX4_SIMULATOR": "sihsim", "PX4_SIM_SPEED_FACTOR": "5",
        "PX4_HOME_LAT": "47.5000000", "PX4_HOME_LON": "8.5000000", "PX4_HOME_ALT": "488.00",
    }  # fmt: skip
    # bare binaries: ArduPilot's defaults found from the binary's place in its checkout, or named
    bare = find_build("ardupilot", sitl_bin=ap / AP_BIN)
    assert (bare.binary, bare.data) == (ap / AP_BIN, ap / AP_PARAMS)
    parm = tmp_path / "my.parm"
    parm.write_text("DISARM_DELAY 0\n")
    assert find_build("ardupilot", sitl_bin=ap / AP_BIN, sitl_params=parm).data == parm
    assert find_build("px4", sitl_bin=p.binary).data == p.data
    # UAV_TWIN_SITL_DIR may name both checkouts
    monkeypatch.setenv(SITL_ENV, f"{ap}{os.pathsep}{px4}")
    assert find_build("ardupilot") == b and find_build("px4") == p


def _one_line(err: SitlError | str) -> str:
    text = str(err)
    assert "\n" not in text and "workspace" not in text and "shared/sitl" not in text, text
    return text


def test_bad_builds_are_one_line_naming_the_layout_and_the_flag(tmp_path, monkeypatch):
    monkeypatch.delenv(SITL_ENV, raising=False)
    checkout = tmp_path / "ardupilot"
    (checkout / AP_PARAMS).parent.mkdir(parents=True)
    (checkout / AP_PARAMS).write_text("")
    px4 = tmp_path / "PX4-Autopilot"
    (px4 / "ROMFS").mkdir(parents=True)
    script = tmp_path / "arducopter"
    script.write_text("#!/bin/sh\nexit 0\n")
    script.chmod(0o755)
    cases = [
        (dict(autopilot="ardupilot"), ["no ardupilot SITL build named", "--sitl-dir DIR", "./waf copter"]),
        (dict(autopilot="px4"), ["no px4 SITL build named", "make px4_sitl", "--sitl-bin FILE"]),
        (
            dict(autopilot="ardupilot", sitl_dir=checkout),
            ["without build/sitl/bin/arducopter", "./waf copter"],
        ),
        (dict(autopilot="px4", sitl_dir=px4), ["without build/px4_sitl_default/bin/px4", "make px4_sitl"]),
        (dict(autopilot="px4", sitl_dir=tmp_path), ["no px4 SITL build there", "px4/run.sh"]),
        (
            dict(autopilot="ardupilot", sitl_bin="/bin/true"),
            ["not an ArduCopter SITL binary", "./waf copter"],
        ),
        (
            dict(autopilot="ardupilot", sitl_bin=script),
            ["not an ELF executable", "build/sitl/bin/arducopter"],
        ),
        (dict(autopilot="px4", sitl_bin=tmp_path / "px4"), ["no such file", "make px4_sitl"]),
        (dict(autopilot="ardupilot", sitl_bin="/bin/true", sitl_dir=checkout), ["give one of them"]),
    ]
    for kw, words in cases:
        with pytest.raises(SitlError) as err:
            find_build(**kw)
        text = _one_line(err.value)
        assert all(w in text for w in words), (kw, text)
    monkeypatch.setenv(SITL_ENV, str(tmp_path / "gone"))
    with pytest.raises(SitlError, match=r"no ardupilot SITL build in UAV_TWIN_SITL_DIR=.*gone: looked for"):
        find_build("ardupilot")


def test_front_door_bad_binary_exits_2_with_nothing_started(tmp_path):
    plan = _plan(tmp_path)
    for verb, flags in (
        ("run", ["--plan", str(plan), "--out", str(tmp_path / "x.mcap"), "--sitl", "ardupilot"]),
        ("sitl", ["--plan", str(plan), "--autopilot", "px4"]),
    ):
        r = subprocess.run(
            uav_twin_argv(verb, *flags, "--sitl-bin", "/bin/true"),
            capture_output=True,
            text=True,
            timeout=60,
            env=env_without_sitl_dir(),
        )
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and "/bin/true: not a" in lines[0], r.stderr
        assert "Traceback" not in r.stderr and "uav-twin run --connect" not in r.stdout
    r = subprocess.run(
        uav_twin_argv(
            "run", "--plan", str(plan), "--out", str(tmp_path / "x.mcap"), "--sitl-bin", "/bin/true"
        ),
        capture_output=True,
        text=True,
        timeout=60,
    )  # a build named without --sitl: not the twin flown in silence
    assert (
        r.returncode == 2 and "give --sitl ardupilot|px4 too" in r.stderr and len(r.stderr.splitlines()) == 1
    )
    assert not (tmp_path / "summary.json").exists() and not (tmp_path / "x.mcap").exists()


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_sitl_starts_a_bare_binary(tmp_path, autopilot):
    tree = stock_tree(tmp_path, autopilot)
    binary = tree / (AP_BIN if autopilot == "ardupilot" else PX4_BUILD / "bin" / "px4")
    flags = ["--sitl-bin", str(binary)]
    if autopilot == "ardupilot":
        flags += ["--sitl-params", str(tree / AP_PARAMS)]
    plan = tmp_path / "one.json"
    from uav_twin.missions.demo import demo_plan

    demo_plan([[0], [1], [0]], spread_m=40.0).save(plan)
    proc = subprocess.Popen(
        uav_twin_argv(
            "sitl",
            "--autopilot",
            autopilot,
            "--plan",
            str(plan),
            "--base-port",
            str(free_base_port(1)),
            *flags,
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env_without_sitl_dir(),
    )
    try:
        line = ""
        while not line.startswith("uav-twin run --connect"):
            line = proc.stdout.readline()  # type: ignore[union-attr]
            assert line, proc.stderr.read()  # type: ignore[union-attr]
        url = line.split("--connect", 1)[1].split()[0].replace("udpin://", "udpin:")
        conn = mavutil.mavlink_connection(url)
        try:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=60)
            assert hb is not None and hb.autopilot == AUTOPILOT_ID[autopilot]
        finally:
            conn.close()
    finally:
        proc.terminate()
        proc.wait(30)
    assert proc.returncode == 0, proc.stderr.read()  # type: ignore[union-attr]


def test_px4_instances_past_9_when_14540_to_14549_are_held():
    """A 17-UAV run holds UDP 14540-14556: PX4 instances 0-9, which send there, are passed over and
    later ones (the ground station writing first) get a listen port of their own."""
    import socket

    from uav_twin.missions.sitl import SitlBuild, SitlFleet

    held = []
    for port in range(14540, 14550):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", port))
            held.append(s)
        except OSError:  # held by someone else already: held all the same
            s.close()
    try:
        fleet = SitlFleet(SitlBuild("px4", Path("/nowhere")), homes=[], base_port=free_base_port(2))
        taken: set[int] = set()
        instances: set[int] = set()
        a, b = (fleet._pick(i, taken, instances) for i in range(2))
        assert a.instance >= 10 and b.instance >= 10 and a.instance != b.instance
        assert a.port != b.port and not {a.port, b.port} & set(range(14540, 14550))
        assert a.remote == ("127.0.0.1", 14580 + a.instance) and a.sysid == a.instance + 1
    finally:
        for s in held:
            s.close()
