"""MAVLink 2 signing in the twin: the fast encoder signs byte-identically to pymavlink;
with a key, vehicles sign what they send (readable without the key, verifiable with it) and reject
and count unsigned or wrongly signed commands and mission uploads; unsigned_uavs stay open."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from support import Gcs, free_base_port
from uav_twin.twin.emulator.fleet import FleetEmulator
from uav_twin.twin.emulator.mavcodec import ENC, FrameWriter
from uav_twin.twin.emulator.signing import enable_signing
from uav_twin.twin.model.scenario import Scenario

M = mavlink
KEY = bytes(range(1, 33))
ITEMS = [(M.MAV_CMD_NAV_TAKEOFF, 6, 0, 0, 0, 0, 0, 0, 30.0), (M.MAV_CMD_NAV_LAND, 6, 0, 0, 0, 0, 0, 0, 0.0)]


@pytest.mark.parametrize("link_id", [0, 1, 200])
def test_fast_encoder_signs_like_pymavlink(link_id: int) -> None:
    mav = M.MAVLink(None, srcSystem=3, srcComponent=1)
    mav.signing.secret_key = KEY
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = 0x123456789A
    w = FrameWriter(3, 1)
    w.enable_signing(KEY, link_id, timestamp=0x123456789A)
    cases = [
        (M.MAVLink_heartbeat_message(2, 12, 81, 4 << 16, 4, 3), ("heartbeat", 2, 12, 81, 4 << 16, 4, 3)),
        (M.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190), ("command_ack", 400, 0, 0, 0, 255, 190)),
        (
            M.MAVLink_named_value_float_message(1000, b"BATT_WH", 123.5),
            ("named_value_float", 1000, b"BATT_WH", 123.5),
        ),
        (M.MAVLink_mission_ack_message(255, 190, 0, 0), ("mission_ack", 255, 190, 0, 0)),  # all-zero payload
    ]
    for i, (msg, (name, *args)) in enumerate(cases * 2):
        mav.seq = i & 0xFF
        ours = w.frame(ENC[name], *args)
        theirs = msg.pack(mav)
        assert ours == theirs, name
        assert ours[2] & 0x01  # incompat_flags: signed
    reader = M.MAVLink(None)
    enable_signing(reader, KEY, link_id=9, sign_outgoing=False, accept_unsigned=())
    reader.signing.timestamp = 0x123456789A
    assert len(reader.parse_buffer(w.frame(ENC["heartbeat"], 2, 12, 81, 0, 4, 3))) == 1
    assert reader.signing.goodsig_count == 1


def test_signed_fleet_rejects_unsigned_commands_and_uploads() -> None:
    base = free_base_port(2)
    with FleetEmulator(
        Scenario(),
        n_uavs=2,
        base_port=base,
        speed=None,
        start_paused=True,
        signing_key=KEY,
        unsigned_uavs={1},
    ) as fleet:
        plain = Gcs(base, target=1)  # no key
        open_gcs = Gcs(base + 1, target=2)
        try:
            # telemetry stays readable without the key, and is signed
            hb = plain.wait_heartbeat(3.0)
            assert hb.get_srcSystem() == 1
            plain.sock.settimeout(2.0)
            raw, _ = plain.sock.recvfrom(65535)
            assert raw[0] == 0xFD and raw[2] & 0x01  # MAVLink 2, incompat_flags: signed
            v0, v1 = fleet.vehicles
            # unsigned command and mission upload: no answer, nothing done, counted
            plain.send(
                M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            )
            plain.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
            plain.send(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))  # accepted unsigned, as ArduPilot
            time.sleep(0.3)
            got = {m.get_type() for m in plain.poll()}
            assert not got & {"COMMAND_ACK", "MISSION_REQUEST_INT", "MISSION_ACK"}
            assert not v0.armed and fleet.links[0].mission.upload is None
            # wrongly signed: rejected and counted as a bad signature
            wrong_mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
            enable_signing(wrong_mav, bytes(32), link_id=5)
            plain.send_raw(
                M.MAVLink_command_long_message(
                    1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
                ).pack(wrong_mav)
            )
            time.sleep(0.2)
            assert not v0.armed
            st = fleet.stats()
            c0 = st["vehicles"][0]
            assert c0["rx_rejected"] == 3 and c0["sig_bad"] == 1 and c0["sig_unsigned_accepted"] >= 1
            assert st["rx_rejected"] == 3 and c0["signed"] and not st["vehicles"][1]["signed"]
            # with the key: accepted, and the vehicle's signatures verify
            enable_signing(plain.mav, KEY, link_id=2)
            plain.queue.clear()
            assert plain.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            assert plain.upload(ITEMS) == M.MAV_MISSION_ACCEPTED
            assert v0.armed and len(v0.mission) == 2
            # a replayed signed frame (same timestamp) is rejected too
            disarm = M.MAVLink_command_long_message(
                1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0
            )
            frame = disarm.pack(plain.mav)
            plain.send_raw(frame)
            assert plain.recv_type("COMMAND_ACK", command=M.MAV_CMD_COMPONENT_ARM_DISARM).result == 0
            assert not v0.armed
            assert plain.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            rejected = fleet.stats()["rx_rejected"]
            plain.send_raw(frame)  # the old disarm again
            time.sleep(0.2)
            assert v0.armed and fleet.stats()["rx_rejected"] == rejected + 1
            assert plain.mav.signing.goodsig_count > 0 and plain.mav.signing.badsig_count == 0
            # the unsigned vehicle (a MAVSDK link) takes unsigned commands and does not sign
            open_gcs.wait_heartbeat(3.0)
            open_gcs.sock.settimeout(2.0)
            raw, _ = open_gcs.sock.recvfrom(65535)
            assert raw[2] & 0x01 == 0
            assert open_gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            assert open_gcs.upload(ITEMS) == M.MAV_MISSION_ACCEPTED and v1.armed
        finally:
            plain.close()
            open_gcs.close()
