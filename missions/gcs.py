"""A small pymavlink ground station for many vehicles at once, on one thread.

Each vehicle is a UDP endpoint that we *listen* on (PX4 SITL convention: vehicle ``i`` sends
to ``127.0.0.1:base_port + i``; we answer to whatever address it sent from).  One
``select`` loop reads every socket, parses with a per-link ``MAVLink.parse_buffer`` and hands
messages to the caller; protocol transactions (mission upload / download, commands) are
non-blocking state machines advanced by the same loop, so all vehicles are served at once.

Mission protocol (mavlink.io "Mission Protocol"): upload MISSION_COUNT -> MISSION_REQUEST_INT
(seq) -> MISSION_ITEM_INT ... -> MISSION_ACK; download MISSION_REQUEST_LIST -> MISSION_COUNT ->
MISSION_REQUEST_INT (seq) -> MISSION_ITEM_INT ... -> MISSION_ACK.  Timeout 1500 ms per step and
5 retries (the protocol's recommended defaults) before the transaction fails; items are also
re-sent whenever the vehicle re-requests them.  Commands (COMMAND_LONG) wait for COMMAND_ACK
with the same timeout and retry counting ``confirmation``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import json.encoder
import os
import re
import select
import socket
import struct
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink

from uav_twin.missions.items import MissionItem
from uav_twin.twin.errors import UavTwinError

PROTOCOL_TIMEOUT_S = 1.5
PROTOCOL_RETRIES = 5
GCS_SYSID = 255
GCS_COMPID = 190


class LinkError(UavTwinError):
    """A vehicle link could not be opened, or a vehicle did not answer."""


def parse_url(url: str) -> tuple[str, int]:
    """``udpin://HOST:PORT``, ``udpin:HOST:PORT``, ``udp://HOST:PORT`` or ``udp://:PORT`` -> (host, port)."""
    m = re.fullmatch(r"(?:udpin|udp)(?::/{0,2}|://)\[?([^\]]*?)\]?:(\d{1,5})", url.strip())
    if not m:
        raise LinkError(
            f"--connect {url!r}: expected a UDP listen address like udpin://0.0.0.0:14540 "
            "or udpin:127.0.0.1:14540"
        )
    host, port = m.group(1) or "0.0.0.0", int(m.group(2))
    if not 0 < port < 65536:
        raise LinkError(f"--connect {url!r}: port {port} out of range 1..65535")
    return host, port


@dataclass
class Link:
    """One vehicle endpoint."""

    index: int
    host: str
    port: int
    sock: socket.socket
    mav: Any
    remote: tuple[str, int] | None = None
    sysid: int = 0
    compid: int = 0
    last_rx_wall: float = 0.0
    rx_count: int = 0
    bad: list[int] = field(default_factory=lambda: [0, 0])  # bad CRC, unknown id
    timeout_s: float = PROTOCOL_TIMEOUT_S  # per protocol step (transactions on this link default to it)
    retries: int = 0  # protocol retries (a step resent after its timeout, an item re-requested)
    on_retry: Callable[[Link, str], None] | None = None  # told of each retry (the executor logs it)

    def retried(self, what: str) -> None:
        self.retries += 1
        if self.on_retry is not None:
            self.on_retry(self, what)

    def send(self, msg: Any) -> None:
        if self.remote is None:
            return
        buf = msg.pack(self.mav)  # signed when signing is on for this link (twin.signing.enable_signing)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        with contextlib.suppress(OSError):  # a vanished vehicle shows up as silence, which is reported
            self.sock.sendto(buf, self.remote)


def open_link(index: int, host: str, port: int) -> Link:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    try:
        sock.bind((host, port))
    except OSError as err:
        sock.close()
        if err.errno == errno.EADDRINUSE:
            raise LinkError(
                f"udp port {port} is already in use (stop the other client or pick another port)"
            ) from None
        raise LinkError(f"cannot listen on udp {host}:{port}: {err.strerror}") from None
    sock.setblocking(False)
    mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)  # our sender (pack)
    return Link(index=index, host=host, port=port, sock=sock, mav=mav)


# --------------------------------------------------------------------------- fast decoding
try:  # pymavlink's own C CRC when fastcrc is installed
    from pymavlink.generator.mavcrc import mcrf4xx as _mcrf4xx
except ImportError:  # pragma: no cover
    _mcrf4xx = None
if _mcrf4xx is None:  # pragma: no cover
    from uav_twin.twin.mavcodec import crc_mcrf4xx as _crc_fallback

    def _crc(data: bytes, extra: int) -> int:
        return _crc_fallback(data + bytes((extra,)))
else:

    def _crc(data: bytes, extra: int) -> int:
        return _mcrf4xx(bytes((extra,)), _mcrf4xx(data, 0xFFFF))


def _jfloat(x: float) -> str:
    return repr(x) if x - x == 0.0 else "null"  # finite (x - x is nan for nan and inf)


_jstr = json.encoder.encode_basestring_ascii  # what json.dumps does to a str
_NONFINITE = re.compile(r"(?<![\w.])-?(?:nan|inf)(?![\w.])")


def _fix_nonfinite(s: str) -> str:
    """JSON text with Python's nan / inf / -inf reprs made null."""
    return _NONFINITE.sub("null", s)


def _cstr(b: Any) -> str:
    if isinstance(b, bytes):
        return b.split(b"\0", 1)[0].decode("utf-8", "replace")
    return str(b)


class MsgType:
    """One MAVLink message type: its pymavlink class, a generated struct decoder to a dict."""

    __slots__ = ("cls", "crc_extra", "decode", "fieldnames", "msgid", "name", "size", "to_json")

    def __init__(self, cls: type):
        self.cls = cls
        self.name = cls.msgname
        self.msgid = cls.id
        self.crc_extra = cls.crc_extra
        self.fieldnames = tuple(cls.fieldnames)
        st = struct.Struct(cls.unpacker.format)
        self.size = st.size
        types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
        where: dict[str, str] = {}
        k = 0
        for name, alen in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
            if types[name] == "char":
                where[name] = f"_s(v[{k}])"
                k += 1
            elif alen:
                where[name] = f"list(v[{k}:{k + alen}])"
                k += alen
            else:
                where[name] = f"v[{k}]"
                k += 1
        body = ", ".join(f"{n!r}: {where[n]}" for n in cls.fieldnames)
        ns: dict[str, Any] = {"_u": st.unpack, "_s": _cstr, "_fl": _jfloat, "_js": _jstr, "_j": ",".join}
        exec(f"def decode(b):\n    v = _u(b)\n    return {{{body}}}\n", ns)
        self.decode = ns["decode"]
        # JSON of a decoded dict, keys in field order; NaN/inf become null (what json.loads reads back)
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        has_str = any(types[n] == "char" for n in cls.fieldnames)
        parts = []
        for n in cls.fieldnames:
            ft, alen, ref = types[n], lengths[n], f"d[{n!r}]"
            if ft == "char":
                val = f"{{_js({ref})}}"
            elif ft in ("float", "double"):
                if has_str:  # a text field could hold 'nan': check each float
                    val = f"[{{_j(map(_fl, {ref}))}}]" if alen else f"{{_fl({ref})}}"
                else:  # repr, then one check of the whole text for nan / inf
                    val = f"[{{_j(map(repr, {ref}))}}]" if alen else f"{{{ref}!r}}"
            else:
                val = f"[{{_j(map(str, {ref}))}}]" if alen else f"{{{ref}}}"
            parts.append(f'"{n}":{val}')
        text = 'f"""{{' + ",".join(parts) + '}}"""'
        if has_str or not any(types[n] in ("float", "double") for n in cls.fieldnames):
            src = f"def to_json(d):\n    return {text}\n"
        else:
            src = (
                f"def to_json(d):\n    s = {text}\n"
                "    if 'nan' in s or 'inf' in s:  # a non-finite float (the regex leaves key names alone)\n"
                "        s = _fix(s)\n"
                "    return s\n"
            )
        ns["_fix"] = _fix_nonfinite
        exec(src, ns)
        self.to_json = ns["to_json"]


MSG_TYPES: dict[int, MsgType] = {}


def msg_type(msgid: int) -> MsgType | None:
    t = MSG_TYPES.get(msgid)
    if t is None:
        cls = mavlink.mavlink_map.get(msgid)
        if cls is None:
            return None
        t = MSG_TYPES[msgid] = MsgType(cls)
    return t


_ZEROS = bytes(300)


def decode_datagram(data: bytes, out: list, stats: list[int]) -> None:
    """Append ``(MsgType, sysid, compid, fields)`` for every valid MAVLink 1/2 frame in ``data``.

    Frames with a bad CRC or an unknown message id are skipped (``stats``: [bad, unknown]);
    MAVLink 2 payloads trimmed of trailing zeros are zero-extended, as the spec says.
    """
    i = 0
    n = len(data)
    get = MSG_TYPES.get
    while i < n:
        stx = data[i]
        if stx == 0xFD:
            if i + 12 > n:
                return
            ln = data[i + 1]
            end = i + 12 + ln + (13 if data[i + 2] & 1 else 0)
            if end > n:
                return
            msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            t = get(msgid) or msg_type(msgid)
            if t is None:  # unknown id (another dialect) or a false start: resync on the next magic
                stats[1] += 1
                i += 1
                continue
            p_end = i + 10 + ln
            if _crc(data[i + 1 : p_end], t.crc_extra) != data[p_end] | (data[p_end + 1] << 8):
                stats[0] += 1
                i += 1
                continue
            payload = data[i + 10 : p_end]
            if ln < t.size:
                payload += _ZEROS[: t.size - ln]
            elif ln > t.size:
                payload = payload[: t.size]
            out.append((t, data[i + 5], data[i + 6], t.decode(payload)))
            i = end
        elif stx == 0xFE:
            if i + 8 > n:
                return
            ln = data[i + 1]
            end = i + 8 + ln
            if end > n:
                return
            t = get(data[i + 5]) or msg_type(data[i + 5])
            p_end = i + 6 + ln
            if t is None or _crc(data[i + 1 : p_end], t.crc_extra) != data[p_end] | (data[p_end + 1] << 8):
                stats[0] += 1
                i += 1
                continue
            payload = data[i + 6 : p_end]
            if ln < t.size:
                payload += _ZEROS[: t.size - ln]
            out.append((t, data[i + 3], data[i + 4], t.decode(payload[: t.size])))
            i = end
        else:
            a = data.find(b"\xfd", i + 1)
            b = data.find(b"\xfe", i + 1)
            if a < 0 and b < 0:
                return
            i = a if b < 0 else b if a < 0 else min(a, b)


class Msg:
    """A decoded message as an object: ``msg.seq``, ``msg.get_type()`` (what transactions read)."""

    __slots__ = ("_d", "_t", "comp", "src")

    def __init__(self, t: MsgType, d: dict[str, Any], src: int = 0, comp: int = 0):
        self._t, self._d, self.src, self.comp = t, d, src, comp

    def __getattr__(self, key: str) -> Any:
        try:
            return self._d[key]
        except KeyError:
            raise AttributeError(key) from None

    def get_type(self) -> str:
        return self._t.name

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's name
        return self.src

    def get_srcComponent(self) -> int:  # noqa: N802
        return self.comp

    def to_dict(self) -> dict[str, Any]:
        return dict(self._d)


# --------------------------------------------------------------------------- transactions
@dataclass
class Transaction:
    """Base of a non-blocking protocol exchange with one vehicle."""

    link: Link
    timeout_s: float | None = None  # None: the link's (PROTOCOL_TIMEOUT_S unless set)
    retries: int = PROTOCOL_RETRIES
    done: bool = False
    error: str | None = None
    _deadline: float = 0.0
    _tries: int = 0

    def __post_init__(self) -> None:
        if self.timeout_s is None:
            self.timeout_s = self.link.timeout_s

    def _arm(self) -> None:
        self._deadline = time.monotonic() + self.timeout_s

    def fail(self, why: str) -> None:
        self.done, self.error = True, why

    def tick(self, now: float) -> None:
        if self.done or now < self._deadline:
            return
        if self._tries >= self.retries:
            self.fail(self.timeout_reason())
            return
        self._tries += 1
        self.link.retried(
            f"{self.retry_stage()}: no answer in {self.timeout_s:g} s, retry {self._tries}/{self.retries}"
        )
        self.resend()
        self._arm()

    # subclasses
    def start(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def resend(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def on_message(self, msg: Any) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def timeout_reason(self) -> str:
        return "no answer"

    def retry_stage(self) -> str:
        return type(self).__name__.lower()


def item_msg(link: Link, it: MissionItem) -> Any:
    return mavlink.MAVLink_mission_item_int_message(
        link.sysid,
        link.compid,
        it.seq,
        it.frame,
        it.command,
        it.current,
        it.autocontinue,
        it.param1,
        it.param2,
        it.param3,
        it.param4,
        it.x,
        it.y,
        it.z,
        it.mission_type,
    )


def item_from_msg(m: Any) -> MissionItem:
    return MissionItem(
        seq=m.seq,
        command=m.command,
        param1=m.param1,
        param2=m.param2,
        param3=m.param3,
        param4=m.param4,
        x=m.x,
        y=m.y,
        z=m.z,
        frame=m.frame,
        current=m.current,
        autocontinue=m.autocontinue,
        mission_type=getattr(m, "mission_type", 0),
    )


@dataclass
class Upload(Transaction):
    items: list[MissionItem] = field(default_factory=list)
    _last_sent: int = -1
    requested: int = 0
    _sent_seqs: set[int] = field(default_factory=set)

    def start(self) -> None:
        self._send_count()
        self._arm()

    def _send_count(self) -> None:
        self.link.send(
            mavlink.MAVLink_mission_count_message(self.link.sysid, self.link.compid, len(self.items), 0)
        )

    def resend(self) -> None:
        if self._last_sent < 0:
            self._send_count()
        else:
            self.link.send(item_msg(self.link, self.items[self._last_sent]))

    def on_message(self, msg: Any) -> None:
        t = msg.get_type()
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if getattr(msg, "mission_type", 0) != 0:
                return
            seq = msg.seq
            if not 0 <= seq < len(self.items):
                self.fail(f"vehicle requested item {seq} of a {len(self.items)}-item mission")
                return
            if seq in self._sent_seqs:  # the vehicle asks again: its request or our item was lost
                self.link.retried(f"mission upload: item {seq} re-requested by the vehicle")
            self._sent_seqs.add(seq)
            self.link.send(item_msg(self.link, self.items[seq]))
            self._last_sent = seq
            self.requested += 1
            self._tries = 0
            self._arm()
        elif t == "MISSION_ACK" and getattr(msg, "mission_type", 0) == 0:
            if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                if self._last_sent == len(self.items) - 1 or not self.items:
                    self.done = True
                # an ACCEPTED before the last item is a stale ack of an earlier transfer: ignore
            else:
                name = mavlink.enums["MAV_MISSION_RESULT"].get(msg.type)
                self.fail(f"mission rejected: {name.name if name else msg.type}")

    def retry_stage(self) -> str:
        return "mission upload: " + ("MISSION_COUNT" if self._last_sent < 0 else f"item {self._last_sent}")

    def timeout_reason(self) -> str:
        stage = "MISSION_COUNT" if self._last_sent < 0 else f"item {self._last_sent}"
        return f"mission upload timed out after {stage} ({self.retries} retries of {self.timeout_s:g} s)"


@dataclass
class Download(Transaction):
    count: int = -1
    items: list[MissionItem] = field(default_factory=list)

    def start(self) -> None:
        self.resend()
        self._arm()

    def _request(self, seq: int) -> None:
        self.link.send(mavlink.MAVLink_mission_request_int_message(self.link.sysid, self.link.compid, seq, 0))

    def resend(self) -> None:
        if self.count < 0:
            self.link.send(mavlink.MAVLink_mission_request_list_message(self.link.sysid, self.link.compid, 0))
        elif len(self.items) < self.count:
            self._request(len(self.items))

    def on_message(self, msg: Any) -> None:
        t = msg.get_type()
        if getattr(msg, "mission_type", 0) != 0:
            return
        if t == "MISSION_COUNT" and self.count < 0:
            self.count = msg.count
            self._tries = 0
            if self.count == 0:
                self._finish()
            else:
                self._request(0)
                self._arm()
        elif t == "MISSION_ITEM_INT" and self.count >= 0 and msg.seq == len(self.items):
            self.items.append(item_from_msg(msg))
            self._tries = 0
            if len(self.items) == self.count:
                self._finish()
            else:
                self._request(len(self.items))
                self._arm()

    def _finish(self) -> None:
        self.link.send(
            mavlink.MAVLink_mission_ack_message(
                self.link.sysid, self.link.compid, mavlink.MAV_MISSION_ACCEPTED, 0
            )
        )
        self.done = True

    def retry_stage(self) -> str:
        return "mission download: " + (
            "MISSION_REQUEST_LIST" if self.count < 0 else f"item {len(self.items)}"
        )

    def timeout_reason(self) -> str:
        stage = "MISSION_REQUEST_LIST" if self.count < 0 else f"item {len(self.items)}"
        return f"mission download timed out at {stage} ({self.retries} retries of {self.timeout_s:g} s)"


@dataclass
class Command(Transaction):
    command: int = 0
    params: tuple[float, ...] = (0.0,) * 7
    result: int | None = None

    def start(self) -> None:
        self.resend()
        self._arm()

    def resend(self) -> None:
        p = (tuple(self.params) + (0.0,) * 7)[:7]
        self.link.send(
            mavlink.MAVLink_command_long_message(
                self.link.sysid, self.link.compid, self.command, min(self._tries, 255), *p
            )
        )

    def on_message(self, msg: Any) -> None:
        if msg.get_type() == "COMMAND_ACK" and msg.command == self.command:
            if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
                self._arm()
                return
            self.result = msg.result
            if msg.result == mavlink.MAV_RESULT_ACCEPTED:
                self.done = True
            else:
                name = mavlink.enums["MAV_RESULT"].get(msg.result)
                self.fail(f"command {self.command} refused: {name.name if name else msg.result}")

    def retry_stage(self) -> str:
        name = mavlink.enums["MAV_CMD"].get(self.command)
        return f"command {name.name if name else self.command}"

    def timeout_reason(self) -> str:
        return f"command {self.command} not acknowledged ({self.retries} retries of {self.timeout_s:g} s)"


# --------------------------------------------------------------------------- the station
class GroundStation:
    """All vehicle links and their open transactions, driven by :meth:`poll`."""

    def __init__(self, links: list[Link]):
        self.links = links
        self._by_fd = {lk.sock.fileno(): lk for lk in links}
        self._fds = list(self._by_fd)
        self.transactions: dict[int, Transaction] = {}
        self.on_message: Callable[[Link, MsgType, dict[str, Any]], None] | None = None
        self.hb = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
        )
        self._last_hb = 0.0

    @classmethod
    def listen(cls, endpoints: Iterable[tuple[str, int]]) -> GroundStation:
        links: list[Link] = []
        try:
            for i, (host, port) in enumerate(endpoints):
                links.append(open_link(i, host, port))
        except BaseException:
            for lk in links:
                lk.sock.close()
            raise
        return cls(links)

    def close(self) -> None:
        for lk in self.links:
            with contextlib.suppress(OSError):
                lk.sock.close()

    def __enter__(self) -> GroundStation:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def begin(self, tx: Transaction) -> Transaction:
        self.transactions[tx.link.index] = tx
        tx.start()
        return tx

    def poll(self, timeout_s: float = 0.05, max_datagrams: int = 64) -> int:
        """Read what has arrived (waiting up to ``timeout_s``), dispatch it; returns messages handled.

        At most ``max_datagrams`` per link per call, so the caller keeps control of a busy stream.
        ``on_message(link, msgtype, fields)`` is called for every message, in arrival order per link.
        """
        n = 0
        try:
            ready, _, _ = select.select(self._fds, [], [], timeout_s)
        except (OSError, ValueError):
            return 0
        now = time.monotonic()
        handler = self.on_message
        decoded: list = []
        for fd in ready:
            lk = self._by_fd[fd]
            sock = lk.sock
            n0 = n
            tx = self.transactions.get(lk.index)
            for _ in range(max_datagrams):
                try:
                    data, addr = sock.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                lk.remote = addr
                decoded.clear()
                decode_datagram(data, decoded, lk.bad)
                if not decoded:
                    continue
                lk.last_rx_wall = now
                for t, src, comp, d in decoded:
                    if not lk.sysid and t.msgid == 0 and d["type"] != mavlink.MAV_TYPE_GCS:
                        lk.sysid, lk.compid = src, comp
                    n += 1
                    if tx is not None and not tx.done:
                        tx.on_message(Msg(t, d, src, comp))
                    if handler is not None:
                        handler(lk, t, d)
            lk.rx_count += n - n0
        for tx in list(self.transactions.values()):
            tx.tick(now)
        if now - self._last_hb >= 1.0:
            self._last_hb = now
            for lk in self.links:
                lk.send(self.hb)
        return n

    def run_all(self, txs: list[Transaction], deadline_s: float = 60.0) -> None:
        """Start every transaction (one per link) and poll until all are done."""
        for tx in txs:
            self.begin(tx)
        end = time.monotonic() + deadline_s
        while not all(tx.done for tx in txs):
            self.poll(0.02)
            if time.monotonic() > end:
                for tx in txs:
                    if not tx.done:
                        tx.fail("transaction deadline passed")
        for tx in txs:
            self.transactions.pop(tx.link.index, None)

    def wait_heartbeats(self, timeout_s: float) -> list[Link]:
        """Poll until every link has a vehicle (HEARTBEAT seen); returns the links still silent."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if all(lk.sysid for lk in self.links):
                return []
            self.poll(0.05)
        return [lk for lk in self.links if not lk.sysid]


def upload_and_verify(
    gs: GroundStation, missions: list[list[MissionItem]], attempts: int = 1
) -> list[str | None]:
    """Upload each link's mission concurrently, download it back and compare; per link an error or None.

    ``attempts`` > 1: a link whose upload or read-back failed (e.g. its 5 protocol retries ran out on
    a lossy link) is uploaded again from MISSION_COUNT, up to ``attempts`` times in all; each repeat
    counts as a retry of the link."""
    errors: list[str | None] = [None] * len(gs.links)
    todo = list(range(len(gs.links)))
    for attempt in range(max(1, attempts)):
        if attempt:
            for k in todo:
                gs.links[k].retried(f"mission upload repeated from the start ({errors[k]})")
        errs = _upload_and_verify_once(gs, [gs.links[k] for k in todo], [missions[k] for k in todo])
        for k, e in zip(todo, errs, strict=True):
            errors[k] = e
        todo = [k for k in todo if errors[k] is not None]
        if not todo:
            break
    return errors


def _upload_and_verify_once(
    gs: GroundStation, links: list[Link], missions: list[list[MissionItem]]
) -> list[str | None]:
    ups = [Upload(link=lk, items=m) for lk, m in zip(links, missions, strict=True)]
    gs.run_all(ups)
    errors: list[str | None] = [u.error for u in ups]
    pos = {lk.index: k for k, lk in enumerate(links)}
    downs = [Download(link=lk) for lk, e in zip(links, errors, strict=True) if e is None]
    gs.run_all(downs)
    for d in downs:
        k = pos[d.link.index]
        if d.error:
            errors[k] = d.error
            continue
        want = [it.key() for it in missions[k]]
        got = [it.key() for it in d.items]
        if want != got:
            bad = next(
                (j for j, (a, b) in enumerate(zip(want, got, strict=False)) if a != b),
                min(len(want), len(got)),
            )
            errors[k] = (
                f"mission read back differs from the upload at item {bad} ({len(got)} of {len(want)} items)"
            )
    return errors


def command_all(gs: GroundStation, command: int, params: tuple[float, ...] = ()) -> list[str | None]:
    txs = [Command(link=lk, command=command, params=params) for lk in gs.links]
    gs.run_all(txs)
    return [t.error for t in txs]


def free_udp_port(port: int, host: str = "127.0.0.1") -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        s.close()
