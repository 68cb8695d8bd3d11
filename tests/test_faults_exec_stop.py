"""Executor faults, stopping: SIGINT/SIGTERM end a run cleanly; --attach after a SIGKILL; signing."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from support import free_base_port, run_argv, sigkill_when_grown, twin_argv, udpin_urls, wait_for_size
from uav_twin.missions import gcs
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.mcaplog import LogReader
from uav_twin.tools.replay import replay_log
from uav_twin.twin.model.scenario import save_scenario

SCHED = [[1, 0], [0, 1], [2, 0], [0, 1], [0, 0]]  # feasible at night (no harvest)


@pytest.mark.parametrize("sig,on_stop", [(signal.SIGTERM, "land"), (signal.SIGINT, "hold")])
def test_signal_ends_the_run_cleanly(tmp_path, sig, on_stop):
    plan = tmp_path / "p.json"
    demo_plan(SCHED, spread_m=40.0).save(plan)
    out = tmp_path / "day.mcap"
    proc = subprocess.Popen(
        run_argv(plan, out, "--speed", "1200", "--base-port", str(free_base_port(2)), "--on-stop", on_stop),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert wait_for_size(out, 150_000, 40.0), f"{out} did not grow"
        time.sleep(2.0)  # into hour 1
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + int(sig), (proc.returncode, stderr)
    assert "Traceback" not in stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    stopped = summary["run"]["stopped"]
    assert stopped["signal"] == sig.name and stopped["on_stop"] == on_stop and 0 < stopped["at_h"] < 5
    rd = LogReader(out)
    list(rd.records())
    assert rd.complete and "summary" in rd.metadata  # the MCAP is closed, with its summary
    rep = replay_log(out)
    events = [e[2] for e in rep.events]
    want = "told to land: accepted" if on_stop == "land" else "told to hold: accepted"
    assert sum(want in e for e in events) == 2, events[-6:]
    assert "objective" in stdout


def test_attach_after_sigkill_completes_the_day(tmp_path):
    p = demo_plan(SCHED, spread_m=40.0)
    plan = tmp_path / "p.json"
    p.save(plan)
    scen = tmp_path / "s.json"
    save_scenario(p.scenario, scen)
    base = free_base_port(2)
    urls = udpin_urls(base, 2)
    twin = subprocess.Popen(
        twin_argv(2, base, scen, "--speed", "1500", "--start-paused"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first = tmp_path / "first.mcap"
        run1_argv = run_argv(plan, first, "--connect", *urls, "--quiet")
        grew = sigkill_when_grown(
            run1_argv, first, 150_000, 40.0, after_s=1.5, stdout=subprocess.PIPE, stderr=subprocess.PIPE
        )
        assert grew, f"{first} did not grow"
        killed = replay_log(first)  # reads back up to its last chunk
        assert killed.truncated and killed.messages > 1000
        second = tmp_path / "second.mcap"
        r = subprocess.run(
            run_argv(plan, second, "--connect", *urls, "--attach"),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 0, r.stderr
        s = json.loads((tmp_path / "summary.json").read_text())
        assert s["run"]["attached"] and s["totals"]["schedule_followed"]
        assert s["totals"]["items_missed"] == 0
        assert 0 < s["totals"]["hours_observed"] <= len(SCHED)
        rep = replay_log(second)
        events = [e[2] for e in rep.events]
        assert any("attached: 2 UAV(s) hold their mission, 0 re-uploaded" in e for e in events), events[:5]
        # nothing was uploaded again: no MISSION_REQUEST_INT in the second log
        assert not any(t.endswith("/MISSION_REQUEST_INT") for t in rep.topics)
    finally:
        twin.terminate()
        twin.wait(10)


def test_signing_key_signs_what_the_executor_sends(tmp_path):
    key_file = tmp_path / "key"
    key_file.write_text("a passphrase for the fleet")
    from uav_twin.twin.emulator.signing import enable_signing, load_key

    key = load_key(key_file)
    gs = gcs.GroundStation.listen([("127.0.0.1", 0)])
    veh = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    veh.bind(("127.0.0.1", 0))
    veh.settimeout(2.0)
    try:
        lk = gs.links[0]
        enable_signing(lk.mav, key, link_id=0)
        lk.remote, lk.sysid, lk.compid = veh.getsockname(), 1, 1
        for _ in range(3):
            lk.send(mavlink.MAVLink_mission_count_message(1, 1, 3, 0))
        good = mavlink.MAVLink(None)
        enable_signing(good, key, sign_outgoing=False, accept_unsigned=())
        wrong = mavlink.MAVLink(None)
        enable_signing(wrong, load_key(tmp_path / "key")[::-1], sign_outgoing=False, accept_unsigned=())
        seqs = []
        for _ in range(3):
            data, _ = veh.recvfrom(4096)
            assert data[2] & 0x01  # MAVLINK_IFLAG_SIGNED
            (m,) = good.parse_buffer(data)
            assert m.get_type() == "MISSION_COUNT" and m.count == 3
            seqs.append(m.get_seq())
            with pytest.raises(mavlink.MAVError, match="signature"):
                wrong.parse_buffer(data)  # a receiver with another key rejects it
        assert seqs == sorted(seqs) and len(set(seqs)) == 3
        assert good.signing.goodsig_count == 3 and wrong.signing.badsig_count == 3
    finally:
        veh.close()
        gs.close()
