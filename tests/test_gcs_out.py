"""A live view: ``uav-twin run --gcs-out udp:HOST:PORT`` mirrors every vehicle's MAVLink to a ground
station (here a real pymavlink listener, as QGroundControl would listen on 14550): every vehicle's
HEARTBEAT and GLOBAL_POSITION_INT under its own system id; what the listener sends back reaches the
vehicles only with ``--gcs-control`` (without, the run says once that it is dropped); the run's own
ports pass over the listener's port, which it holds; bad ``--gcs-out`` is one line, exit 2."""

from __future__ import annotations

import os
import shutil
import subprocess
import textwrap
import time

import pytest
from pymavlink import mavutil

from support import free_base_port, run_argv, run_in_netns
from uav_twin.cli import main
from uav_twin.missions.demo import demo_plan

SCHED = [[1, 0, 1], [0, 1, 1], [2, 0, 0]]  # 3 UAVs, 3 hours, feasible at night
LISTENER_SYSID = 254  # the listener's own system id: the vehicles' answers to it name it
REQUEST_MESSAGE = mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE
AUTOPILOT_VERSION = mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION


def _fly_beside_listener(tmp_path, *flags: str) -> tuple[subprocess.CompletedProcess, dict, set]:
    """A run of the 3-UAV plan at speed max mirrored to a pymavlink listener whose port lies among the
    run's vehicle ports (base + 1).  The listener asks every vehicle it hears for its AUTOPILOT_VERSION
    (COMMAND_LONG REQUEST_MESSAGE) until the run ends.  Returns the run, the message names seen per
    system id, and the (sysid, result) of the COMMAND_ACKs addressed to the listener."""
    plan = tmp_path / "plan.json"
    demo_plan(SCHED, spread_m=40.0).save(plan)
    base = free_base_port(4)
    port = base + 1  # a fleet of 3 from base would take it: it passes over
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=LISTENER_SYSID)
    argv = run_argv(plan, tmp_path / "day.mcap", "--speed", "max", "--base-port", str(base))
    proc = subprocess.Popen(
        [*argv, "--gcs-out", f"udp:127.0.0.1:{port}", *flags],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    seen: dict[int, set[str]] = {}
    acks: set[tuple[int, int]] = set()
    asked = 0.0
    try:
        while proc.poll() is None:
            msg = gcs.recv_match(blocking=True, timeout=0.1)
            if msg is not None and msg.get_type() != "BAD_DATA":
                seen.setdefault(msg.get_srcSystem(), set()).add(msg.get_type())
                if msg.get_type() == "COMMAND_ACK" and msg.target_system == LISTENER_SYSID:
                    acks.add((msg.get_srcSystem(), msg.result))
            if seen and time.monotonic() - asked > 0.2:
                asked = time.monotonic()
                for sysid in seen:
                    gcs.mav.command_long_send(
                        sysid, 1, REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
                    )
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        gcs.close()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), seen, acks


def test_the_listener_sees_every_vehicle_and_only_watches_without_gcs_control(tmp_path):
    run, seen, acks = _fly_beside_listener(tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    assert sorted(seen) == [1, 2, 3], seen  # each vehicle under its own system id
    for sysid, names in seen.items():
        assert {"HEARTBEAT", "GLOBAL_POSITION_INT"} <= names, (sysid, sorted(names))
        assert "AUTOPILOT_VERSION" not in names, sysid  # asked for, never passed on
    assert acks == set()
    assert run.stderr.count("give --gcs-control") == 1, run.stderr[-3000:]
    report = next(line for line in run.stderr.splitlines() if "mirrored to" in line)
    assert "of 3 vehicles" in report and " 0 dropped" not in report, report


def test_gcs_control_passes_the_listeners_commands_on(tmp_path):
    run, seen, acks = _fly_beside_listener(tmp_path, "--gcs-control")
    assert run.returncode == 0, run.stderr[-3000:]
    assert sorted(seen) == [1, 2, 3], seen
    assert acks == {(s, mavutil.mavlink.MAV_RESULT_ACCEPTED) for s in (1, 2, 3)}, acks
    for sysid, names in seen.items():
        assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "AUTOPILOT_VERSION"} <= names, (sysid, sorted(names))
    assert "give --gcs-control" not in run.stderr
    assert "passed on to the vehicles" in run.stderr, run.stderr[-3000:]


@pytest.mark.skipif(
    os.geteuid() != 0 or not shutil.which("unshare") or not shutil.which("ip"),
    reason="needs root with unshare and ip (a network namespace of its own for the fixed port 14550)",
)
def test_a_run_mirrored_to_a_listener_holding_14550_flies(tmp_path):
    """In a network namespace of its own: a listener holds 14550 as QGroundControl does; a run whose
    ports would include it (3 UAVs from 14548) passes over it and mirrors the fleet there."""
    plan = tmp_path / "plan.json"
    demo_plan(SCHED, spread_m=40.0).save(plan)
    script = textwrap.dedent(
        f"""
        import subprocess, sys
        from pymavlink import mavutil
        gcs = mavutil.mavlink_connection("udpin:127.0.0.1:14550")
        p = subprocess.Popen({run_argv(plan, tmp_path / "day.mcap", "--speed", "max")!r}
                             + ["--base-port", "14548", "--gcs-out", "udp:127.0.0.1:14550", "--quiet"],
                             stderr=subprocess.PIPE, text=True)
        beats = set()
        while p.poll() is None:
            m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
            if m is not None:
                beats.add(m.get_srcSystem())
        print("RC", p.returncode, "BEATS", sorted(beats))
        print(p.stderr.read()[-2000:], file=sys.stderr)
        """
    )
    r = run_in_netns(script, tmp_path, timeout=300)
    assert "RC 0 BEATS [1, 2, 3]" in r.stdout, r.stdout + r.stderr[-3000:]


@pytest.mark.parametrize(
    "flags,words",
    [
        (["--gcs-out", "tcp:127.0.0.1:14550"], ["--gcs-out", "udp:HOST:PORT"]),
        (["--gcs-out", "udp:127.0.0.1"], ["--gcs-out", "udp:HOST:PORT"]),
        (["--gcs-out", "udp:127.0.0.1:70000"], ["--gcs-out", "out of range"]),
        (["--gcs-out", "udp:127.0.0.1:0"], ["--gcs-out", "out of range"]),
        (["--gcs-control"], ["--gcs-control", "--gcs-out"]),
        (["--gcs-out", "udp:no.such.host.invalid:14550"], ["--gcs-out", "cannot resolve"]),
    ],
)
def test_bad_gcs_out_is_one_line_exit_2_nothing_started(tmp_path, capsys, flags, words):
    out = tmp_path / "day.mcap"
    assert main(["run", "--out", str(out), "--no-progress", *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert all(w in err for w in words), err
    assert not out.exists() and not (tmp_path / "summary.json").exists()


def test_the_runs_vehicle_ports_pass_over_14550_and_the_gcs_out_port():
    from uav_twin.missions.config import LinkConfig, RunConfig
    from uav_twin.twin.emulator.ports import client_port

    cfg = RunConfig(link=LinkConfig(gcs_out="udp:127.0.0.1:14545"))
    assert cfg.avoid_ports == {14545, 14550} and RunConfig().avoid_ports == {14550}
    ports = [client_port(14540, i, cfg.avoid_ports) for i in range(17)]
    assert ports == [*range(14540, 14545), *range(14546, 14550), *range(14551, 14559)]
