"""Hostile and malformed input over real loopback UDP: random bytes, truncated frames,
bad CRCs, valid frames with random fields and messages for other targets sent to every vehicle
for a bounded time.  No crash, heartbeats keep their 2 Hz, a mission upload right after works,
and the twin counts what it dropped.  Bad mission items get the right MISSION_ACK and never a
half-accepted mission."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from support import LINK_LOST_S, Gcs, free_base_port, fuzz_fleet, paused_fleet, schedule_mission
from uav_twin.twin.emulator.fleet import FleetEmulator
from uav_twin.twin.emulator.signing import enable_signing
from uav_twin.twin.model.scenario import Scenario

M = mavlink
FUZZ_S = 4.0
KEY = bytes(range(100, 132))


def _upload_retrying(gcs: Gcs, items, timeout: float = 6.0) -> int:
    """Upload; DENIED (another partner's upload still live) is retried, as a GCS would."""
    deadline = time.monotonic() + timeout
    while True:
        gcs.queue.clear()
        res = gcs.upload(items, timeout=3.0)
        if res != M.MAV_MISSION_DENIED or time.monotonic() > deadline:
            return res
        time.sleep(0.3)


def test_fuzz_every_vehicle_then_upload_works() -> None:
    """Vehicle 1 signs (its GCS has the key), vehicle 2 does not."""
    n = 2
    base = free_base_port(n)
    s = Scenario()
    with FleetEmulator(s, n_uavs=n, base_port=base, speed=60.0, signing_key=KEY, unsigned_uavs={1}) as fleet:
        gcss = [Gcs(base + i, target=i + 1) for i in range(n)]
        try:
            for g in gcss:
                g.wait_heartbeat(3.0)
            before = fleet.stats()
            res = fuzz_fleet(fleet, gcss, FUZZ_S, seed=7)
            assert fleet.running and fleet.error is None
            st = fleet.stats()
            print(
                f"fuzz {FUZZ_S:g} s: {res['sent']} datagrams sent, heartbeats {res['heartbeats']}, "
                f"worst gap {res['hb_max_gap_s']:.2f} s (client), {st['heartbeat_max_gap_s']:.2f} s (twin); "
                f"twin: {st['rx_messages'] - before['rx_messages']:.0f} accepted, {st['rx_bad']:.0f} bad, "
                f"{st['rx_wrong_target']:.0f} wrong target, {st['rx_rejected']:.0f} rejected (signing), "
                f"{st['rx_errors']:.0f} handler errors; refused {st['cmd_refused']:.0f} commands, "
                f"{st['mission_refused']:.0f} mission items / uploads"
            )
            assert res["sent"] > 1000
            # the heartbeats kept coming: no vehicle went quiet long enough to be called lost
            assert res["hb_max_gap_s"] < LINK_LOST_S
            assert min(res["heartbeats"]) >= 1
            assert st["heartbeat_max_gap_s"] < LINK_LOST_S
            # what it dropped is counted, per kind and per vehicle
            assert st["rx_bad"] > 100 and st["rx_wrong_target"] > 100
            kinds = ("rx_bad", "rx_wrong_target", "rx_rejected", "rx_errors")
            assert st["rx_dropped"] == sum(st[k] for k in kinds)
            signed, plain = st["vehicles"]
            assert signed["rx_bad"] > 0 and signed["rx_rejected"] > 100  # unsigned: rejected first
            assert plain["rx_bad"] > 0 and plain["rx_wrong_target"] > 0 and plain["rx_rejected"] == 0
            enable_signing(gcss[0].mav, KEY, link_id=7)
            # a mission upload right after works, on every vehicle
            items = schedule_mission(s, [0] * 6 + [2] * 8 + [0])
            for i, g in enumerate(gcss):
                time.sleep(0.2)
                g.poll()
                assert _upload_retrying(g, items) == M.MAV_MISSION_ACCEPTED
                assert len(fleet.vehicles[i].mission) == len(items)
                assert [it.command for it in fleet.vehicles[i].mission] == [it[0] for it in items]
        finally:
            for g in gcss:
                g.close()


@pytest.fixture
def fleet_gcs():
    with paused_fleet(free_base_port(1)) as fleet_and_gcs:
        yield fleet_and_gcs


LAT, LON = int(39.5071e7), int(-84.7452e7)
GOOD = [
    (M.MAV_CMD_NAV_TAKEOFF, 6, 0, 0, 0, 0, LAT, LON, 30.0),
    (M.MAV_CMD_NAV_WAYPOINT, 6, 0, 0, 0, 0, LAT + 1000, LON, 30.0),
    (M.MAV_CMD_NAV_LAND, 6, 0, 0, 0, 0, LAT, LON, 0.0),
]


@pytest.mark.parametrize(
    ("bad", "ack"),
    [
        ((M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_BODY_FRD, 0, 0, 0, 0, LAT, LON, 30.0), "UNSUPPORTED_FRAME"),
        ((M.MAV_CMD_NAV_WAYPOINT, 99, 0, 0, 0, 0, LAT, LON, 30.0), "UNSUPPORTED_FRAME"),
        ((M.MAV_CMD_DO_SET_SERVO, 2, 1, 1500, 0, 0, 0, 0, 0.0), "UNSUPPORTED"),
        ((31000, 6, 0, 0, 0, 0, LAT, LON, 30.0), "UNSUPPORTED"),
        ((M.MAV_CMD_NAV_WAYPOINT, 6, 0, 0, 0, 0, int(-91e7), LON, 30.0), "INVALID_PARAM5_X"),
        ((M.MAV_CMD_NAV_WAYPOINT, 6, 0, 0, 0, 0, LAT, 2**31 - 1, 30.0), "INVALID_PARAM6_Y"),
        ((M.MAV_CMD_NAV_WAYPOINT, 6, 0, 0, 0, 0, LAT, LON, math.nan), "INVALID_PARAM7"),
        ((M.MAV_CMD_NAV_WAYPOINT, 6, 0, 0, 0, 0, LAT, LON, -5.0), "INVALID_PARAM7"),
        ((M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_INT, 0, 0, 0, 0, LAT, LON, 0.0), "INVALID_PARAM7"),
        ((M.MAV_CMD_NAV_DELAY, 2, -1, 12, 75, 0, 0, 0, 0.0), "INVALID_PARAM3"),
        ((M.MAV_CMD_NAV_DELAY, 2, math.inf, 0, 0, 0, 0, 0, 0.0), "INVALID_PARAM1"),
        ((M.MAV_CMD_DO_CHANGE_SPEED, 2, 7, 5, 0, 0, 0, 0, 0.0), "INVALID_PARAM1"),
    ],
)
def test_bad_item_is_refused_and_old_mission_kept(fleet_gcs, bad, ack) -> None:
    """A bad item in the middle of an upload: the right MISSION_ACK, and the old mission intact."""
    fleet, gcs = fleet_gcs
    assert gcs.upload(GOOD) == M.MAV_MISSION_ACCEPTED
    v = fleet.vehicles[0]
    kept = [(it.command, it.x, it.y, it.z) for it in v.mission]
    mid = v.mission_id
    assert gcs.upload([GOOD[0], bad, GOOD[2]]) == getattr(M, f"MAV_MISSION_{ack}")
    assert [(it.command, it.x, it.y, it.z) for it in v.mission] == kept and v.mission_id == mid
    # the vehicle is not left in an upload: the next one goes through at once
    assert gcs.upload(GOOD[:2]) == M.MAV_MISSION_ACCEPTED and len(v.mission) == 2
    assert fleet.stats()["mission_refused"] == 1  # the refusal is counted


def test_bad_sequence_numbers(fleet_gcs) -> None:
    fleet, gcs = fleet_gcs
    v = fleet.vehicles[0]
    assert gcs.upload(GOOD) == M.MAV_MISSION_ACCEPTED
    mid = v.mission_id

    def item(seq: int, it=GOOD[0]):
        cmd, fr, p1, p2, p3, p4, x, y, z = it
        return M.MAVLink_mission_item_int_message(1, 1, seq, fr, cmd, 0, 1, p1, p2, p3, p4, x, y, z, 0)

    gcs.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
    assert gcs.recv_type("MISSION_REQUEST_INT").seq == 0
    for seq in (2, 7, 65535):  # ahead of the one asked for, out of range: asked again for 0
        gcs.send(item(seq))
        assert gcs.recv_type("MISSION_REQUEST_INT").seq == 0
    gcs.send(item(0))
    assert gcs.recv_type("MISSION_REQUEST_INT").seq == 1
    gcs.send(item(0))  # a repeat of the previous item: asked again for 1, not stored twice
    assert gcs.recv_type("MISSION_REQUEST_INT").seq == 1
    assert v.mission_id == mid  # nothing accepted halfway
    gcs.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_OPERATION_CANCELLED, 0))  # GCS gives up
    time.sleep(0.1)
    assert v.mission_id == mid and len(v.mission) == 3
    # download of an item that does not exist
    gcs.send(M.MAVLink_mission_request_int_message(1, 1, 3, 0))
    assert gcs.recv_type("MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE
    # an item with no upload going on
    gcs.send(item(1))
    assert gcs.recv_type("MISSION_ACK").type == M.MAV_MISSION_ERROR
    assert v.mission_id == mid


def test_stale_upload_of_another_partner_does_not_lock_the_vehicle(fleet_gcs, monkeypatch) -> None:
    from uav_twin.twin.emulator.link import mission as link_mission

    monkeypatch.setattr(link_mission, "MISSION_RETRY_S", 0.3)
    fleet, gcs = fleet_gcs
    other = M.MAVLink(None, srcSystem=42, srcComponent=190)
    gcs.send_raw(M.MAVLink_mission_count_message(1, 1, 5, 0).pack(other))  # then never sends items
    time.sleep(0.05)
    assert gcs.upload(GOOD) == M.MAV_MISSION_DENIED  # the other partner's upload is live
    time.sleep(0.4)
    gcs.send(M.MAVLink_mission_count_message(1, 1, 3, 0))  # the stale upload is cancelled, ours starts
    ack = gcs.recv_type("MISSION_ACK", target_system=42)
    assert ack.type == M.MAV_MISSION_OPERATION_CANCELLED
    gcs.recv_type("MISSION_REQUEST_INT", seq=0)
    gcs.queue.clear()
    assert gcs.upload(GOOD) == M.MAV_MISSION_ACCEPTED
    assert len(fleet.vehicles[0].mission) == 3
