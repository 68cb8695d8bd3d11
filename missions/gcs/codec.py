"""Fast MAVLink decoding: a generated ``struct`` decoder (and JSON writer) per message type, from
pymavlink's dialect; CRC checked with pymavlink's C ``mcrf4xx``; MAVLink 1 and 2, trimmed payloads
zero-extended, signatures skipped, bad CRCs and unknown ids resynced and counted."""

from __future__ import annotations

import json
import json.encoder
import re
import struct
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

try:  # pymavlink's own C CRC when fastcrc is installed
    from pymavlink.generator.mavcrc import mcrf4xx as _mcrf4xx
except ImportError:  # pragma: no cover
    _mcrf4xx = None
if _mcrf4xx is None:  # pragma: no cover
    from uav_twin.twin.emulator.mavcodec import crc_mcrf4xx as _crc_fallback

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


def decode_datagram(data: bytes, out: list, stats: list[int], seqs: list[int] | None = None) -> None:
    """Append ``(MsgType, sysid, compid, fields)`` for every valid MAVLink 1/2 frame in ``data``
    (and its sequence number to ``seqs``, when given).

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
            if seqs is not None:
                seqs.append(data[i + 4])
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
            if seqs is not None:
                seqs.append(data[i + 2])
            i = end
        else:
            a = data.find(b"\xfd", i + 1)
            b = data.find(b"\xfe", i + 1)
            if a < 0 and b < 0:
                return
            i = a if b < 0 else b if a < 0 else min(a, b)


class SeqGaps:
    """Frames lost on the way from one sender, counted from its MAVLink sequence numbers (8 bits,
    wrapping): a jump forward of k means k - 1 frames lost; a step back (a duplicate, a frame
    reordered) is no loss and does not move the count on."""

    __slots__ = ("last", "lost", "seen")

    def __init__(self) -> None:
        self.last: int | None = None
        self.seen = 0
        self.lost = 0

    def add(self, seq: int) -> None:
        if self.last is not None:
            gap = (seq - self.last - 1) & 0xFF
            if gap >= 128:  # behind the last one
                self.seen += 1
                return
            self.lost += gap
        self.last = seq
        self.seen += 1

    def forget(self) -> None:
        """After an outage: the next frame starts the count again (what an outage lost is no loss)."""
        self.last = None

    def loss(self) -> float:
        """The fraction of frames lost (0 before any were seen)."""
        total = self.seen + self.lost
        return self.lost / total if total else 0.0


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
