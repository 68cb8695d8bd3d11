"""MAVLink 2 signing over real loopback UDP: signed commands pass, unsigned or wrongly signed are rejected."""

from __future__ import annotations

import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from uav_twin.twin.emulator.signing import enable_signing, load_key, signing_stats
from uav_twin.twin.model.errors import UavTwinError

KEY = bytes(range(32))


class _Sock:
    """A file-like sink for MAVLink's send() that writes to a UDP peer."""

    def __init__(self, sock: socket.socket, peer):
        self.sock, self.peer = sock, peer

    def write(self, data: bytes) -> None:
        self.sock.sendto(data, self.peer)


def _pair():
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.1", 0))
    a.settimeout(2.0)
    b.settimeout(2.0)
    return a, b


def _receive(mav: mavlink2.MAVLink, sock: socket.socket, n: int) -> list:
    got = []
    for _ in range(n):
        data = sock.recv(512)
        try:
            msgs = mav.parse_buffer(data) or []
        except mavlink2.MAVError:
            msgs = []
        got += [m for m in msgs if m.get_type() != "BAD_DATA"]
    return got


def _command(mav: mavlink2.MAVLink) -> None:
    mav.command_long_send(1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)


def test_signed_unsigned_and_wrong_key():
    veh_sock, gcs_sock = _pair()
    veh_addr, gcs_addr = veh_sock.getsockname(), gcs_sock.getsockname()
    vehicle = mavlink2.MAVLink(_Sock(veh_sock, gcs_addr), srcSystem=1, srcComponent=1)
    enable_signing(vehicle, KEY, link_id=1)

    good = mavlink2.MAVLink(_Sock(gcs_sock, veh_addr), srcSystem=255, srcComponent=190)
    enable_signing(good, KEY, link_id=2)
    _command(good)
    assert [m.get_type() for m in _receive(vehicle, veh_sock, 1)] == ["COMMAND_LONG"]

    unsigned = mavlink2.MAVLink(_Sock(gcs_sock, veh_addr), srcSystem=254, srcComponent=190)
    _command(unsigned)
    unsigned.heartbeat_send(6, 8, 0, 0, 0)  # heartbeats stay accepted unsigned
    wrong = mavlink2.MAVLink(_Sock(gcs_sock, veh_addr), srcSystem=253, srcComponent=190)
    enable_signing(wrong, bytes(32), link_id=3)
    _command(wrong)
    got = _receive(vehicle, veh_sock, 3)
    assert [m.get_type() for m in got] == ["HEARTBEAT"]
    stats = signing_stats(vehicle)
    assert stats["good"] == 1 and stats["bad"] == 1 and stats["rejected"] == 2
    assert stats["unsigned_accepted"] == 1

    # Telemetry signed by the vehicle stays readable by a client without the key.
    vehicle.sys_status_send(0, 0, 0, 500, 15000, -1, 80, 0, 0, 0, 0, 0, 0)
    reader = mavlink2.MAVLink(None)
    msgs = _receive(reader, gcs_sock, 1)
    assert [m.get_type() for m in msgs] == ["SYS_STATUS"] and msgs[0].battery_remaining == 80
    veh_sock.close()
    gcs_sock.close()


def test_key_files(tmp_path):
    hexkey = tmp_path / "k.hex"
    hexkey.write_text(KEY.hex() + "\n")
    assert load_key(hexkey) == KEY
    phrase = tmp_path / "k.txt"
    phrase.write_text("correct horse battery staple")
    assert len(load_key(phrase)) == 32 and load_key(phrase) != KEY
    with pytest.raises(UavTwinError, match="not found"):
        load_key(tmp_path / "nope")
    (tmp_path / "empty").write_text("")
    with pytest.raises(UavTwinError, match="empty"):
        load_key(tmp_path / "empty")
