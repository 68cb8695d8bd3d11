"""The ground station's fast MAVLink decoder and its mission-protocol retries."""

from __future__ import annotations

import json
import math
import random
import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from uav_twin.missions import gcs
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.dialects import plan_missions
from uav_twin.twin.model.errors import UavTwinError


def _pymav_dict(msg) -> dict:
    d = msg.to_dict()
    d.pop("mavpackettype")
    return d


def _random_msgs(rng: random.Random, n: int):
    out = []
    for _ in range(n):
        out += [
            mavlink.MAVLink_global_position_int_message(
                rng.randrange(2**32),
                rng.randrange(-(2**31), 2**31),
                rng.randrange(-(2**31), 2**31),
                rng.randrange(-9999, 99999),
                rng.randrange(0, 2000000),
                rng.randrange(-300, 300),
                0,
                rng.randrange(-300, 300),
                rng.randrange(0, 36000),
            ),
            mavlink.MAVLink_named_value_float_message(
                rng.randrange(2**32), b"E_HARV", rng.uniform(-1e3, 1e3)
            ),
            mavlink.MAVLink_battery_status_message(
                0,
                0,
                0,
                32767,
                [rng.randrange(65536)] + [65535] * 9,
                rng.randrange(-32768, 32767),
                rng.randrange(-(2**31), 2**31),
                rng.randrange(-(2**31), 2**31),
                rng.randrange(-1, 101),
                0,
                1,
                [0, 0, 0, 0],
                0,
                0,
            ),
            mavlink.MAVLink_heartbeat_message(2, 12, 157, (4 << 16) | (4 << 24), 4, 3),
            mavlink.MAVLink_mission_item_reached_message(rng.randrange(65536)),
            mavlink.MAVLink_statustext_message(4, b"Battery empty", 0, 0),
            mavlink.MAVLink_mission_item_int_message(
                1, 1, 3, 6, 16, 0, 1, 0.0, 1.5, -2.0, float("nan"), 395070000, -847452000, 300.0, 0
            ),
            mavlink.MAVLink_attitude_message(
                rng.randrange(2**32), 0.1, -0.2, 3.0, float("inf"), -float("inf"), 0.0
            ),
        ]
    return out


@pytest.mark.parametrize("v1", [False, True])
def test_decoder_matches_pymavlink(v1):
    rng = random.Random(7)
    tx = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    if v1:
        tx.WIRE_PROTOCOL_VERSION = "1.0"
    msgs = _random_msgs(rng, 20)
    frames = []
    for m in msgs:
        if v1 and m.id > 255:
            continue
        frames.append((m, m.pack(tx, force_mavlink1=v1)))
    data = b"\x00garbage\xfd\x01" + b"".join(f for _, f in frames)  # junk first: resync
    out, stats = [], [0, 0]
    gcs.decode_datagram(data, out, stats)
    assert len(out) == len(frames)
    rx = mavlink.MAVLink(None)
    for (m, f), (t, src, comp, d) in zip(frames, out, strict=True):
        assert t.name == m.get_type() and (src, comp) == (3, 1)
        want = _pymav_dict(rx.parse_buffer(f)[0])  # what pymavlink decodes from the same bytes
        # the generated JSON reads back as the fields, non-finite floats as null
        back = json.loads(t.to_json(d))
        assert back == {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in d.items()}
        assert set(d) == set(want)
        for k, v in want.items():
            if isinstance(v, float) and math.isnan(v):
                assert math.isnan(d[k])
            else:
                assert d[k] == v, (t.name, k, d[k], v)


def test_decoder_drops_corrupt_frames():
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    good = mavlink.MAVLink_mission_item_reached_message(5).pack(tx)
    bad = bytearray(good)
    bad[-3] ^= 0xFF  # payload byte
    out, stats = [], [0, 0]
    gcs.decode_datagram(bytes(bad) + good, out, stats)
    assert [d["seq"] for _, _, _, d in out] == [5] and stats[0] >= 1


def test_parse_url():
    assert gcs.parse_url("udpin://0.0.0.0:14540") == ("0.0.0.0", 14540)
    assert gcs.parse_url("udpin:127.0.0.1:14541") == ("127.0.0.1", 14541)
    assert gcs.parse_url("udp://:14542") == ("0.0.0.0", 14542)
    with pytest.raises(UavTwinError, match="expected a UDP listen address"):  # bad input, not a link failure
        gcs.parse_url("serial:///dev/ttyUSB0")


class _MissionServer:
    """A one-vehicle mission server on loopback UDP: HEARTBEATs of autopilot ``AUTOPILOT`` every 0.2 s,
    each message it receives handed to :meth:`on`."""

    AUTOPILOT = 12  # MAV_AUTOPILOT_PX4

    def __init__(self, gcs_port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.gcs = ("127.0.0.1", gcs_port)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = mavlink.MAVLink(None)
        self.stop = False

    def send(self, m):
        self.sock.sendto(m.pack(self.mav), self.gcs)

    def on(self, m) -> None:
        raise NotImplementedError

    def run(self):
        last_hb = 0.0
        while not self.stop:
            if time.monotonic() - last_hb > 0.2:
                last_hb = time.monotonic()
                self.send(mavlink.MAVLink_heartbeat_message(2, self.AUTOPILOT, 0, 0, 3, 3))
            try:
                data, _ = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            for m in self.parser.parse_buffer(data) or []:
                self.on(m)


class _Lossy(_MissionServer):
    """A mission server that ignores the first MISSION_COUNT and the first item."""

    def __init__(self, gcs_port: int):
        super().__init__(gcs_port)
        self.items: dict[int, object] = {}
        self.count = None
        self.dropped = {"count": 0, "item": 0}
        self.acked = False

    def on(self, m) -> None:
        t = m.get_type()
        if t == "MISSION_COUNT":
            if not self.dropped["count"]:
                self.dropped["count"] += 1
                return
            self.count = m.count
            self.send(mavlink.MAVLink_mission_request_int_message(255, 190, 0, 0))
        elif t == "MISSION_ITEM_INT":
            if m.seq == 1 and not self.dropped["item"]:
                self.dropped["item"] += 1
                return
            self.items[m.seq] = m
            if len(self.items) == self.count:
                self.acked = True
                self.send(mavlink.MAVLink_mission_ack_message(255, 190, 0, 0))
            else:
                self.send(mavlink.MAVLink_mission_request_int_message(255, 190, len(self.items), 0))


def test_upload_retries_after_the_spec_timeout():
    items = plan_missions(demo_plan([[1], [2]]))[0]
    gs = gcs.GroundStation.listen([("127.0.0.1", 0)])
    port = gs.links[0].sock.getsockname()[1]
    veh = _Lossy(port)
    th = threading.Thread(target=veh.run, daemon=True)
    th.start()
    try:
        assert gs.wait_heartbeats(5.0) == []
        up = gcs.Upload(link=gs.links[0], items=items, timeout_s=0.3)
        t0 = time.monotonic()
        gs.run_all([up], deadline_s=20)
        assert up.error is None and up.done and veh.acked
        assert veh.dropped == {"count": 1, "item": 1}
        assert time.monotonic() - t0 >= 0.6  # two timeouts waited
        assert [veh.items[k].command for k in sorted(veh.items)] == [it.command for it in items]
    finally:
        veh.stop = True
        th.join(2)
        gs.close()


class _AckLost(_MissionServer):
    """A mission server that answers as ArduCopter SITL does: the upload's ACCEPTED is lost
    (``lose_ack``), the mission refused (``refuse``) or the first upload given up after item 0
    (``cancel``), and an item arriving after the upload ended gets MISSION_ACK ERROR; it answers a
    download with what it stored."""

    AUTOPILOT = 3  # MAV_AUTOPILOT_ARDUPILOTMEGA

    def __init__(self, gcs_port: int, lose_ack: bool = True, refuse: bool = False, cancel: bool = False):
        super().__init__(gcs_port)
        self.lose_ack, self.refuse, self.cancel = lose_ack, refuse, cancel
        self.stored: list = []
        self.receiving: dict[int, object] | None = None
        self.count = 0
        self.late = 0  # items answered with ERROR after the upload

    def _ack(self, kind: int) -> None:
        self.send(mavlink.MAVLink_mission_ack_message(255, 190, kind, 0))

    def on(self, m) -> None:
        t = m.get_type()
        if t == "MISSION_COUNT":
            self.receiving, self.count = {}, m.count
            self.send(mavlink.MAVLink_mission_request_int_message(255, 190, 0, 0))
        elif t == "MISSION_ITEM_INT" and self.receiving is None:
            self.late += 1
            self._ack(mavlink.MAV_MISSION_ERROR)
        elif t == "MISSION_ITEM_INT" and self.cancel:  # gives the first upload up after item 0
            self.cancel, self.receiving = False, None
            self._ack(mavlink.MAV_MISSION_OPERATION_CANCELLED)
        elif t == "MISSION_ITEM_INT" and m.seq == len(self.receiving):
            self.receiving[m.seq] = m
            if len(self.receiving) < self.count:
                self.send(mavlink.MAVLink_mission_request_int_message(255, 190, m.seq + 1, 0))
                return
            items, self.receiving = self.receiving, None
            if self.refuse:
                self._ack(mavlink.MAV_MISSION_ERROR)
                return
            self.stored = [items[k] for k in sorted(items)]
            if self.lose_ack:
                self.lose_ack = False  # the first ACCEPTED is lost on the way
            else:
                self._ack(mavlink.MAV_MISSION_ACCEPTED)
        elif t == "MISSION_REQUEST_LIST":
            self.send(mavlink.MAVLink_mission_count_message(255, 190, len(self.stored), 0))
        elif t == "MISSION_REQUEST_INT" and m.seq < len(self.stored):
            self.send(self.stored[m.seq])


@pytest.mark.parametrize("refuse", [False, True])
def test_a_refusal_of_the_last_item_sent_again_is_settled_by_the_read_back(refuse):
    """The upload's ACCEPTED lost, the last item sent again, answered with ERROR: the read-back shows
    the mission stored and the upload stands; a vehicle that refuses the first copy refused it."""
    items = plan_missions(demo_plan([[1], [2]]))[0]
    gs = gcs.GroundStation.listen([("127.0.0.1", 0)])
    veh = _AckLost(gs.links[0].sock.getsockname()[1], lose_ack=not refuse, refuse=refuse)
    th = threading.Thread(target=veh.run, daemon=True)
    th.start()
    seen: list[str] = []
    gs.links[0].on_retry = lambda _lk, what: seen.append(what)
    try:
        assert gs.wait_heartbeats(5.0) == []
        errors = gcs.upload_and_verify(gs, [items], deadline_s=10.0)
        if refuse:
            assert errors[0] == "mission rejected: MAV_MISSION_ERROR" and veh.late == 0 and not veh.stored
            return
        assert errors == [None] and veh.late >= 1
        assert [m.command for m in veh.stored] == [it.command for it in items]
        assert any("MAV_MISSION_ERROR after the last item was sent again" in w for w in seen), seen
    finally:
        veh.stop = True
        th.join(2)
        gs.close()


def test_an_upload_the_vehicle_cancels_is_begun_again():
    """MISSION_ACK OPERATION_CANCELLED (ArduCopter gave up waiting for an item) is no refusal: the
    upload starts again from MISSION_COUNT and the mission is stored."""
    items = plan_missions(demo_plan([[1], [2]]))[0]
    gs = gcs.GroundStation.listen([("127.0.0.1", 0)])
    veh = _AckLost(gs.links[0].sock.getsockname()[1], lose_ack=False, cancel=True)
    th = threading.Thread(target=veh.run, daemon=True)
    th.start()
    try:
        assert gs.wait_heartbeats(5.0) == []
        assert gcs.upload_and_verify(gs, [items], deadline_s=10.0) == [None]
        assert gs.links[0].restarts == 1 and not veh.cancel
        assert [m.command for m in veh.stored] == [it.command for it in items]
    finally:
        veh.stop = True
        th.join(2)
        gs.close()


def test_upload_gives_up_after_5_retries():
    gs = gcs.GroundStation.listen([("127.0.0.1", 0)])
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    try:
        lk = gs.links[0]
        lk.remote, lk.sysid, lk.compid = silent.getsockname(), 1, 1
        up = gcs.Upload(link=lk, items=plan_missions(demo_plan([[1]]))[0], timeout_s=0.05)
        gs.run_all([up], deadline_s=10)
        assert up.error and "5 retries" in up.error
        n = 0
        silent.settimeout(0.1)
        while True:
            try:
                silent.recvfrom(4096)
                n += 1
            except TimeoutError:
                break
        assert n >= 6  # the first MISSION_COUNT and 5 retransmissions (plus GCS heartbeats)
    finally:
        silent.close()
        gs.close()


def test_a_measured_link_sets_its_step_timeout_and_retries():
    """srtt + 4 rttvar bounded to [0.2 s, the protocol's], retries from the loss of answered steps."""
    gs = gcs.GroundStation.listen([("127.0.0.1", 0)])
    try:
        lk = gs.links[0]
        assert lk.step_timeout() == gcs.PROTOCOL_TIMEOUT_S and lk.step_retries() == gcs.PROTOCOL_RETRIES
        lk.rx_count = 1  # heard from, nothing measured: the prior's retries
        assert lk.step_retries() == 13
        for _ in range(20):
            lk.measured(0.01)
        assert lk.step_timeout() == pytest.approx(0.2)  # the floor: 10 ms answers
        for _ in range(20):
            lk.measured(2.0)
        assert lk.step_timeout() == gcs.PROTOCOL_TIMEOUT_S  # never above the protocol's
        lk.lost(40)  # 40 lost tries over 40 answered steps: a step fails about half the time
        q = lk.step_loss()
        assert 0.45 < q < 0.55
        r = lk.step_retries()
        q_hi = q + math.sqrt(q * (1 - q) / (80 + 2))  # one standard error above, 80 steps seen
        assert q_hi ** (r + 1) <= 1.2e-4 < q_hi**r and r > gcs.PROTOCOL_RETRIES
        assert gcs.mission_deadline_s(lk, 50) > gcs.mission_deadline_s(lk, 5) >= 30.0
        assert [gcs.restart_backoff_s(k) for k in (1, 2, 3, 8)] == [0.25, 0.5, 1.0, 8.0]
    finally:
        gs.close()


def test_frames_lost_on_the_way_count_from_sequence_numbers():
    """Gaps in the sender's 8-bit sequence are lost frames; a duplicate or a frame reordered is not; an
    outage starts the count again.  A young link's retries follow its frames before its steps say."""
    g = gcs.SeqGaps()
    for seq in (250, 251, 253, 254, 253, 255, 0, 3):  # 252 lost, 253 again, wrap, 1 and 2 lost
        g.add(seq)
    assert (g.seen, g.lost) == (8, 3) and g.loss() == pytest.approx(3 / 11)
    g.forget()
    g.add(100)  # after an outage: no gap counted
    assert g.lost == 3
    # a datagram of frames decodes with their sequence numbers
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = []
    for k in range(3):
        mav.seq = k
        frames.append(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav))
    data = b"".join(frames)
    out: list = []
    seqs: list[int] = []
    gcs.decode_datagram(data, out, [0, 0], seqs)
    assert len(out) == 3 and seqs == [0, 1, 2]
    gs = gcs.GroundStation.listen([("127.0.0.1", 0)])
    try:
        lk = gs.links[0]
        lk.rx_count = 1
        for k in range(200):  # 40 % of the vehicle's frames lost, no step measured yet
            if k % 5 >= 2:
                lk.frames.add(k & 0xFF)
        assert lk.frames.loss() == pytest.approx(0.4, abs=0.01)
        q = 1 - (1 - lk.frames.loss()) ** 2  # a step needs its request and its answer
        assert q ** (lk.step_retries() + 1) <= 1.2e-4 and lk.step_retries() > 13
    finally:
        gs.close()


class _PreArm(_MissionServer):
    """An ArduCopter-like vehicle whose pre-arm checks pass only after ``refusals`` arm commands: it
    answers each of those MAV_RESULT_FAILED with ArduCopter's text ("Arm: Logging not started")."""

    AUTOPILOT = 3  # MAV_AUTOPILOT_ARDUPILOTMEGA

    def __init__(self, gcs_port: int, refusals: int):
        super().__init__(gcs_port)
        self.refusals, self.arms, self.started = refusals, 0, False

    def on(self, m) -> None:
        if m.get_type() != "COMMAND_LONG":
            return
        result = mavlink.MAV_RESULT_ACCEPTED
        if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.arms += 1
            if self.arms <= self.refusals:
                text = b"Arm: Logging not started"
                self.send(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_CRITICAL, text))
                result = mavlink.MAV_RESULT_FAILED
        elif m.command == mavlink.MAV_CMD_MISSION_START:
            self.started = True
        self.send(mavlink.MAVLink_command_ack_message(m.command, result))


@pytest.mark.parametrize("refusals", [2, 1000])
def test_an_arm_refused_by_a_pre_arm_check_is_asked_again(refusals):
    from uav_twin.missions.bringup import run_jobs, start_job
    from uav_twin.missions.dialects import ARDUPILOT

    gs = gcs.GroundStation.listen([("127.0.0.1", 0)])
    veh = _PreArm(gs.links[0].sock.getsockname()[1], refusals)
    th = threading.Thread(target=veh.run, daemon=True)
    th.start()
    try:
        assert gs.wait_heartbeats(5.0) == []
        items = plan_missions(demo_plan([[1], [2]]), ARDUPILOT)[0]
        t0 = time.monotonic()
        err = run_jobs(gs, {0: start_job(gs.links[0], ARDUPILOT, items, 1, retry_s=1.5)}, deadline_s=20)[0]
        if refusals == 2:  # the third arm passes its checks: armed, then the mission starts
            assert err is None and veh.arms == 3 and veh.started
        else:  # refused for good: given up after the retry window, the mission never started
            assert err == "arm: command 400 refused: MAV_RESULT_FAILED" and not veh.started
            assert veh.arms >= 3 and time.monotonic() - t0 >= 1.5
    finally:
        veh.stop = True
        th.join(2)
        gs.close()
