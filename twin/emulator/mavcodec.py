"""Fast MAVLink 2 frame encoding for the emulator, and the PX4 constants it speaks.

pymavlink's own ``pack`` builds a message object and computes the CRC in a Python loop; the
fleet sends hundreds of thousands of frames per simulated day, so each message type gets a
precomputed :class:`Encoder` (one ``struct`` for the payload, the CRC-16/MCRF4XX done in C by
``binascii.crc_hqx`` on bit-reflected bytes).  Frames are byte-identical to pymavlink's
(checked in the tests), signed ones included (:meth:`FrameWriter.enable_signing`).  Parsing
incoming frames stays with pymavlink.
"""

from __future__ import annotations

import binascii
import hashlib
import struct
import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega
from pymavlink.dialects.v20 import common as mavlink

_REFLECT = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
_HEADER = struct.Struct("<BBBBBBBHB")


def crc_mcrf4xx(data: bytes) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25 checksum) of ``data``, seed 0xFFFF."""
    c = binascii.crc_hqx(data.translate(_REFLECT), 0xFFFF)
    return (_REFLECT[c & 0xFF] << 8) | _REFLECT[c >> 8]


class Encoder:
    """Payload packer for one message type; arguments in pymavlink's ``*_encode`` order."""

    __slots__ = ("_arrays", "_perm", "_struct", "crc_extra", "msgid", "name")

    def __init__(self, msgclass: type):
        self.msgid: int = msgclass.id
        self.name: str = msgclass.msgname
        self.crc_extra: int = msgclass.crc_extra
        self._struct = struct.Struct(msgclass.unpacker.format)
        names = list(msgclass.fieldnames)
        order = list(msgclass.ordered_fieldnames)
        self._perm = tuple(names.index(n) for n in order)
        arrays = []
        for n in order:
            i = msgclass.ordered_fieldnames.index(n)
            ln = msgclass.array_lengths[i]
            is_char = msgclass.fieldtypes[msgclass.fieldnames.index(n)] == "char"
            arrays.append(ln > 0 and not is_char)
        self._arrays = tuple(arrays)

    def payload(self, args: tuple[Any, ...]) -> bytes:
        vals: list[Any] = []
        for i, arr in zip(self._perm, self._arrays, strict=True):
            if arr:
                vals.extend(args[i])
            else:
                vals.append(args[i])
        return self._struct.pack(*vals)


class FrameWriter:
    """MAVLink 2 frames from one (sysid, compid) with its own sequence counter.

    With :meth:`enable_signing` every frame is signed as the MAVLink 2 spec (and pymavlink)
    does: incompat_flags bit 0x01, then link_id, a 48-bit timestamp (10 us units since
    2015-01-01, strictly increasing) and the first 6 bytes of
    SHA-256(secret_key + header + payload + CRC + link_id + timestamp).
    """

    __slots__ = ("compid", "key", "link_id", "sent", "seq", "sysid", "timestamp")

    def __init__(self, sysid: int, compid: int = 1):
        self.sysid = sysid
        self.compid = compid
        self.seq = 0
        self.sent = 0
        self.key: bytes | None = None
        self.link_id = 0
        self.timestamp = 0

    def enable_signing(self, key: bytes, link_id: int = 0, timestamp: int | None = None) -> None:
        """Sign every frame from now on with the 32-byte ``key`` (``timestamp`` None: the clock)."""
        if len(key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
        self.key = bytes(key)
        self.link_id = link_id & 0xFF
        now = int((time.time() - SIGNING_EPOCH_UNIX) * 100_000) if timestamp is None else int(timestamp)
        self.timestamp = max(self.timestamp, now)

    def frame(self, enc: Encoder, *args: Any) -> bytes:
        payload = enc.payload(args).rstrip(b"\x00") or b"\x00"
        msgid = enc.msgid
        key = self.key
        hdr = _HEADER.pack(
            0xFD,
            len(payload),
            0 if key is None else 1,
            0,
            self.seq,
            self.sysid,
            self.compid,
            msgid & 0xFFFF,
            msgid >> 16,
        )
        self.seq = (self.seq + 1) & 0xFF
        self.sent += 1
        body = hdr[1:] + payload
        crc = crc_mcrf4xx(body + bytes((enc.crc_extra,)))
        out = hdr[:1] + body + struct.pack("<H", crc)
        if key is None:
            return out
        out += struct.pack("<BQ", self.link_id, self.timestamp)[:7]
        self.timestamp += 1
        return out + hashlib.sha256(key + out).digest()[:6]


SIGNING_EPOCH_UNIX = 1420070400  # 2015-01-01 00:00 UTC, the MAVLink signing epoch


def _enc(name: str) -> Encoder:
    return Encoder(getattr(mavlink, f"MAVLink_{name}_message"))


ENC = {
    name: _enc(name)
    for name in (
        "heartbeat",
        "sys_status",
        "system_time",
        "battery_status",
        "global_position_int",
        "attitude",
        "extended_sys_state",
        "home_position",
        "mission_current",
        "mission_item_reached",
        "mission_count",
        "mission_request_int",
        "mission_request",
        "mission_item_int",
        "mission_item",
        "mission_ack",
        "named_value_float",
        "command_ack",
        "statustext",
        "param_value",
        "param_error",
        "autopilot_version",
        "timesync",
        "message_interval",
        "gps_raw_int",
        "file_transfer_protocol",
    )
}
#: ArduPilot's own messages (ardupilotmega dialect)
ENC["ekf_status_report"] = Encoder(ardupilotmega.MAVLink_ekf_status_report_message)

# ----------------------------------------------------------------------------- PX4 modes
PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}


def px4_custom_mode(mode: str) -> int:
    """PX4 custom_mode of ``'AUTO.MISSION'``-style names: main << 16 | sub << 24."""
    main, _, sub = mode.partition(".")
    value = PX4_MAIN[main] << 16
    if sub:
        value |= PX4_AUTO_SUB[sub] << 24
    return value
