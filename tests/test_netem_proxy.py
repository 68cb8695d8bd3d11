"""``uav-twin netem``: the twin's impairment as a UDP proxy, on real loopback sockets: unchanged both
ways without impairment, the seed's losses with it, the twin behind it, bad input in one line."""

from __future__ import annotations

import socket
import subprocess
import threading
import time

import pytest
from pymavlink import mavutil

from support import free_base_port, twin_argv, uav_twin_argv
from uav_twin.cli import main
from uav_twin.twin.emulator.netem import ImpairedLink, LinkFaults
from uav_twin.twin.emulator.netproxy import NetemProxy


def _udp(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(2.0)
    return s


def _relay(faults: LinkFaults, seed: int = 0):
    ground = _udp()
    proxy = NetemProxy(0, ("127.0.0.1", ground.getsockname()[1]), faults, seed)
    th = threading.Thread(target=proxy.serve, daemon=True)
    th.start()
    return proxy, th, ground, _udp()


def _receive(sock: socket.socket, quiet_s: float = 0.5) -> list[bytes]:
    got, sock_timeout = [], sock.gettimeout()
    sock.settimeout(quiet_s)
    try:
        while True:
            got.append(sock.recvfrom(65535)[0])
    except TimeoutError:
        return got
    finally:
        sock.settimeout(sock_timeout)


def test_forwards_both_ways_unchanged_without_impairment():
    proxy, th, ground, vehicle = _relay(LinkFaults())
    try:
        sent = [bytes([k]) * (1 + k % 200) for k in range(200)]
        for d in sent:
            vehicle.sendto(d, ("127.0.0.1", proxy.listen_port))
        got = _receive(ground)
        assert got == sent  # every datagram, bit for bit, in order
        back = [b"reply %d" % k for k in range(50)]
        relay = proxy.forwarding_address  # where the ground station's replies go: back to the proxy
        for d in back:
            ground.sendto(d, relay)
        assert _receive(vehicle) == back
    finally:
        proxy.stop()
        th.join(5)
    st = proxy.stats()
    assert (st.up.passed, st.up.dropped, st.down.passed, st.down.dropped) == (200, 0, 50, 0)


def test_loses_what_its_seed_says():
    faults = LinkFaults(loss=0.3)
    proxy, th, ground, vehicle = _relay(faults, seed=11)
    try:
        sent = [b"%04d" % k for k in range(300)]
        for d in sent:
            vehicle.sendto(d, ("127.0.0.1", proxy.listen_port))
            time.sleep(0.0005)  # in order at the proxy
        got = _receive(ground)
    finally:
        proxy.stop()
        th.join(5)
    model = ImpairedLink(faults, seed=11)
    expected = [d for d in sent if model.submit(d, 0.0)]
    assert got == expected
    assert 60 < len(sent) - len(got) < 120  # about 30 % lost
    assert proxy.stats().up.dropped == len(sent) - len(got)


def test_twin_behind_netem_answers_through_it(tmp_path):
    """``uav-twin twin`` sends to the proxy; a pymavlink ground station behind it hears HEARTBEATs
    and reads a parameter through 20 % loss both ways (retrying, as a ground station does)."""
    base = free_base_port(1)
    gs_port = next(p for p in iter(lambda: free_base_port(1), None) if p not in (base, base + 1000))
    scenario = tmp_path / "s.toml"
    scenario.write_text("")
    proxy = subprocess.Popen(
        uav_twin_argv("netem", "--listen", str(base), "--forward", f"127.0.0.1:{gs_port}", "--loss", "0.2",
                      "--seed", "3"),
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    twin = subprocess.Popen(twin_argv(1, base, scenario, "--speed", "10"), stdout=subprocess.DEVNULL)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gs_port}", source_system=255)
    try:
        assert "netem: udp" in proxy.stdout.readline()  # type: ignore[union-attr]
        assert gcs.wait_heartbeat(timeout=20) is not None
        value = None
        for _ in range(20):
            gcs.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
            msg = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if msg is not None and msg.param_id == "MIS_TAKEOFF_ALT":
                value = msg.param_value
                break
        assert value == 2.5
        for _ in range(60):  # 60 requests: about 0.8 x 0.8 of them answered through the loss
            gcs.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
            time.sleep(0.02)
        end, answers = time.monotonic() + 2.0, 0
        while time.monotonic() < end:
            msg = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
            answers += msg is not None
        assert 20 <= answers < 60
    finally:
        for p in (twin, proxy):
            p.terminate()
            p.wait(10)
        gcs.close()
    out = proxy.stdout.read()  # type: ignore[union-attr]
    assert "vehicle -> ground:" in out and "ground -> vehicle:" in out
    lost = [int(line.split(" passed, ")[1].split(" lost")[0]) for line in out.splitlines() if " lost" in line]
    assert len(lost) == 2 and all(n > 0 for n in lost), out  # it did lose, both ways


def test_bad_input_one_line(capsys):
    busy = _udp()
    port = busy.getsockname()[1]
    try:
        for argv, needle in (
            (["--listen", "0", "--forward", "127.0.0.1:9"], "--listen 0: expected a UDP port"),
            (["--listen", "5000", "--forward", "nocolon"], "--forward nocolon: expected HOST:PORT"),
            (["--listen", str(port), "--forward", "127.0.0.1:9"], "cannot bind"),
            (["--listen", "5001", "--forward", "127.0.0.1:9", "--loss", "1.5"], "must be a probability"),
        ):
            assert main(["netem", *argv]) == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and needle in err[0], err
    finally:
        busy.close()


@pytest.mark.sitl
def test_ardupilot_sitl_behind_netem_answers_through_it(tmp_path):
    """A real ArduCopter SITL (`uav-twin sitl`) sends to `uav-twin netem` at 20 % loss both ways; a pymavlink
    ground station behind it hears ArduPilot's HEARTBEAT and reads DISARM_DELAY through the loss."""
    from support import sitl_build_or_skip
    from uav_twin.missions.demo import demo_plan

    sitl_build_or_skip("ardupilot")
    plan = tmp_path / "plan.json"
    demo_plan([[0], [2], [0], [0]], **{"levels.serve": 30.0, "levels.charge": 60.0}).save(plan)
    sitl = subprocess.Popen(
        uav_twin_argv("sitl", "--autopilot", "ardupilot", "--plan", str(plan),
                      "--base-port", str(free_base_port(1))),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    procs = [sitl]
    gcs = None
    try:
        line = ""
        while not line.startswith("uav-twin run --connect"):
            line = sitl.stdout.readline()  # type: ignore[union-attr]
            assert line, sitl.stderr.read()  # type: ignore[union-attr]
        vehicle_port = int(line.split()[-1].rsplit(":", 1)[1])
        gs_port = next(p for p in iter(lambda: free_base_port(1), None) if p != vehicle_port)
        proxy = subprocess.Popen(
            uav_twin_argv("netem", "--listen", str(vehicle_port), "--forward", f"127.0.0.1:{gs_port}",
                          "--loss", "0.2", "--seed", "4"),
            stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        procs.append(proxy)
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gs_port}", source_system=255)
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=30)
        assert hb is not None and hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        for _ in range(60):
            gcs.mav.param_request_read_send(1, 1, b"DISARM_DELAY", -1)
            time.sleep(0.02)
        answers, end = 0, time.monotonic() + 3.0
        while time.monotonic() < end:  # (ArduPilot also sends STAT_RUNTIME now and then)
            msg = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
            answers += msg is not None and msg.param_id == "DISARM_DELAY"
        assert 15 <= answers < 60  # about 0.8 x 0.8 of them come back through the loss
    finally:
        for p in reversed(procs):
            p.terminate()
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
        if gcs is not None:
            gcs.close()
