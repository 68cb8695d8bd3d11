"""MAVLink FTP of one vehicle: what a ground station reads of it, ArduPilot's parameter file.

Where the personality serves it (``ftp_params``), one file can be read: ``@PARAM/param.pck`` (any
``?query`` ignored), the parameter table packed as ArduPilot packs it (``AP_Filesystem_Param``:
magic 0x671b, the count twice, then each parameter as its type, its name after the part it shares
with the name before, and its value), built when the file is opened.  OpenFileRO, ReadFile,
BurstReadFile (every chunk to the end, then a NAK EndOfFile), TerminateSession and ResetSessions are
answered; another file is NAKed FileNotFound, every other request UnknownCommand.  Without
``ftp_params`` every request is NAKed UnknownCommand (AUTOPILOT_VERSION does not claim FTP then), so
a client that tries FTP first (MAVProxy's parameter download) reads the parameters with
PARAM_REQUEST_LIST at once.
"""

from __future__ import annotations

import struct
from typing import Any

from uav_twin.twin.emulator.link.telemetry import Telemetry
from uav_twin.twin.emulator.params import ParamTable

# opcodes
TERMINATE, RESET, OPEN_RO, READ, BURST_READ, ACK, NAK = 1, 2, 4, 5, 15, 128, 129
# NAK errors
EOF, UNKNOWN_COMMAND, FILE_NOT_FOUND, INVALID_SESSION = 6, 7, 10, 4
PARAM_FILE = "@PARAM/param.pck"
MAGIC = 0x671B
DATA_MAX = 239  # bytes of data in one FILE_TRANSFER_PROTOCOL payload
_HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst_complete, pad, offset
#: MAV_PARAM_TYPE -> (param.pck type, struct format)
_PACKED = {2: (1, "<b"), 4: (2, "<h"), 6: (3, "<i"), 9: (4, "<f")}


def pack_params(table: ParamTable) -> bytes:
    """The parameter table as ArduPilot's ``@PARAM/param.pck``."""
    n = len(table.names)
    out = bytearray(struct.pack("<HHH", MAGIC, n, n))
    last = b""
    for name in table.names:
        raw = name.encode()
        common = 0
        while common < min(len(raw) - 1, len(last), 15) and raw[common] == last[common]:
            common += 1
        kind, fmt = _PACKED[table.specs[name].ptype]
        value = table.get(name)
        suffix = raw[common:]
        out += bytes((kind, common | (len(suffix) - 1) << 4)) + suffix
        out += struct.pack(fmt, value if kind == 4 else int(value))
        last = raw
    return bytes(out)


class FtpServer:
    """The FILE_TRANSFER_PROTOCOL requests of one vehicle (one session at a time)."""

    def __init__(self, table: ParamTable, telemetry: Telemetry, serve_params: bool):
        self.table = table
        self.telemetry = telemetry
        self.serve_params = serve_params
        self.file: bytes | None = None  # the open file's bytes
        self.session = 0

    def on_request(self, msg: Any, partner: tuple[int, int]) -> None:
        req = bytes(msg.payload)
        if len(req) < _HEADER.size:
            return
        seq, session, opcode, size, _r, _b, _p, offset = _HEADER.unpack_from(req)
        data = req[_HEADER.size : _HEADER.size + size]
        reply = _Reply(self.telemetry, partner, seq, session, opcode)
        if not self.serve_params:
            reply.nak(UNKNOWN_COMMAND)
        elif opcode == OPEN_RO:
            self._open(data.split(b"\0", 1)[0].decode("ascii", "replace"), session, reply)
        elif opcode in (READ, BURST_READ):
            self._read(offset, size, opcode == BURST_READ, session, reply)
        elif opcode in (TERMINATE, RESET):
            self.file = None
            reply.ack(offset, b"")
        else:
            reply.nak(UNKNOWN_COMMAND)

    def _open(self, path: str, session: int, reply: _Reply) -> None:
        if path.split("?", 1)[0] != PARAM_FILE:
            reply.nak(FILE_NOT_FOUND)
            return
        self.file, self.session = pack_params(self.table), session
        reply.ack(0, struct.pack("<I", len(self.file)))

    def _read(self, offset: int, size: int, burst: bool, session: int, reply: _Reply) -> None:
        """ReadFile: ``size`` bytes at ``offset``; BurstReadFile: chunks of ``size`` to the end, then
        a NAK EndOfFile at the end's offset."""
        f = self.file
        if f is None or session != self.session:
            reply.nak(INVALID_SESSION)
            return
        step = min(size or DATA_MAX, DATA_MAX)
        while offset < len(f):
            reply.ack(offset, f[offset : offset + step])
            offset += step
            if not burst:
                return
        reply.nak(EOF, min(offset, len(f)))


class _Reply:
    """The answers to one request (ACK / NAK frames queued on the telemetry)."""

    def __init__(self, telemetry: Telemetry, partner: tuple[int, int], seq: int, session: int, opcode: int):
        self.telemetry, self.partner = telemetry, partner
        self.seq, self.session, self.opcode = (seq + 1) & 0xFFFF, session, opcode

    def ack(self, offset: int, data: bytes) -> None:
        self._send(ACK, offset, data)

    def nak(self, error: int, offset: int = 0) -> None:
        self._send(NAK, offset, bytes((error,)))

    def _send(self, opcode: int, offset: int, data: bytes) -> None:
        head = _HEADER.pack(self.seq, self.session, opcode, len(data), self.opcode, 0, 0, offset)
        payload = list((head + data).ljust(251, b"\0"))
        self.telemetry.reply("file_transfer_protocol", 0, self.partner[0], self.partner[1], payload)
