"""The flight log: an MCAP file for Foxglove, written with the foxglove SDK's (Rust) MCAP writer.

Layout (every message JSON-encoded, every channel with a JSON Schema):

* ``/uav<i>/mavlink/<MESSAGE>`` every MAVLink message received from UAV ``i`` (schema
  ``mavlink.<MESSAGE>``, generated from pymavlink's message definition);
* ``/uav<i>/location`` ``foxglove.LocationFix`` (Map panel);
* ``/scene`` ``foxglove.SceneUpdate``: every UAV, its level and its coverage disk (3D panel);
* ``/tf`` ``foxglove.FrameTransform``: ``site`` (ENU at the plan origin) -> ``uav<i>``;
* ``/events`` ``foxglove.Log``: item reached, mode changes, deviations, warnings;
* ``/uav<i>/twin/battery`` ``uavtwin.ShadowBattery``: the energy shadow of a vehicle that reports no
  battery energy of its own (a real autopilot; every vehicle with ``run --energy-model``), beside the
  consumption the vehicle measured itself;
* ``/executor/retries`` ``uavtwin.Retry``: every protocol retry;
* metadata ``plan``/``scenario``/``run``/``summary`` and attachments ``plan.json``/``scenario.json``.

``log_time`` is simulated time: nanoseconds since the Unix epoch of the real UTC instant in the
simulated day.  Chunks (LZ4) are closed at least every ``flush_every_s`` of wall time, so a run
killed with SIGKILL leaves a file readable up to its last whole chunk.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

# --------------------------------------------------------------------------- JSON Schemas
_TIME = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
}


def _obj(title: str, props: dict[str, Any], required: list[str] | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"title": title, "type": "object", "properties": props}
    out["required"] = list(props) if required is None else required
    return out


_NUM = {"type": "number"}
_STR = {"type": "string"}
_VEC3 = _obj("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM})
_QUAT = _obj("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_POSE = _obj("foxglove.Pose", {"position": _VEC3, "orientation": _QUAT})
_COLOR = _obj("foxglove.Color", {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
_KV = _obj("foxglove.KeyValuePair", {"key": _STR, "value": _STR})


def _arr(item: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": item}


def _schema(title: str, desc: str, props: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {"title": title, "description": desc, "type": "object", "properties": props, "required": required}


LOCATION_FIX = _schema(
    "foxglove.LocationFix",
    "A navigation satellite fix",
    {
        "timestamp": _TIME,
        "frame_id": _STR,
        "latitude": _NUM,
        "longitude": _NUM,
        "altitude": _NUM,
        "position_covariance": {"type": "array", "items": _NUM, "minItems": 9, "maxItems": 9},
        "position_covariance_type": {"type": "integer", "enum": [0, 1, 2, 3]},
        "color": _COLOR,
    },
    [
        "timestamp",
        "frame_id",
        "latitude",
        "longitude",
        "altitude",
        "position_covariance",
        "position_covariance_type",
    ],
)

FRAME_TRANSFORM = _schema(
    "foxglove.FrameTransform",
    "A transform between two reference frames in 3D space",
    {
        "timestamp": _TIME,
        "parent_frame_id": _STR,
        "child_frame_id": _STR,
        "translation": _VEC3,
        "rotation": _QUAT,
    },
    ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
)

LOG = _schema(
    "foxglove.Log",
    "A log message",
    {
        "timestamp": _TIME,
        "level": {"type": "integer", "enum": [0, 1, 2, 3, 4, 5], "description": "1 debug .. 5 fatal"},
        "message": _STR,
        "name": _STR,
        "file": _STR,
        "line": {"type": "integer", "minimum": 0},
    },
    ["timestamp", "level", "message", "name", "file", "line"],
)

_CYLINDER = _obj(
    "foxglove.CylinderPrimitive",
    {"pose": _POSE, "size": _VEC3, "bottom_scale": _NUM, "top_scale": _NUM, "color": _COLOR},
)
_SPHERE = _obj("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_CUBE = _obj("foxglove.CubePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_TEXT = _obj(
    "foxglove.TextPrimitive",
    {
        "pose": _POSE,
        "billboard": {"type": "boolean"},
        "font_size": _NUM,
        "scale_invariant": {"type": "boolean"},
        "color": _COLOR,
        "text": _STR,
    },
)
_LINE = _obj(
    "foxglove.LinePrimitive",
    {
        "type": {"type": "integer", "enum": [0, 1, 2]},
        "pose": _POSE,
        "thickness": _NUM,
        "scale_invariant": {"type": "boolean"},
        "points": _arr(_VEC3),
        "color": _COLOR,
        "colors": _arr(_COLOR),
        "indices": _arr({"type": "integer"}),
    },
)
_ENTITY = _obj(
    "foxglove.SceneEntity",
    {
        "timestamp": _TIME,
        "frame_id": _STR,
        "id": _STR,
        "lifetime": _obj("duration", {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}),
        "frame_locked": {"type": "boolean"},
        "metadata": _arr(_KV),
        "arrows": _arr({"type": "object"}),
        "cubes": _arr(_CUBE),
        "spheres": _arr(_SPHERE),
        "cylinders": _arr(_CYLINDER),
        "lines": _arr(_LINE),
        "triangles": _arr({"type": "object"}),
        "texts": _arr(_TEXT),
        "models": _arr({"type": "object"}),
    },
    [
        "timestamp",
        "frame_id",
        "id",
        "lifetime",
        "frame_locked",
        "metadata",
        "arrows",
        "cubes",
        "spheres",
        "cylinders",
        "lines",
        "triangles",
        "texts",
        "models",
    ],
)
SCENE_UPDATE = _schema(
    "foxglove.SceneUpdate",
    "An update to the entities displayed in a 3D scene",
    {
        "deletions": _arr(
            _obj(
                "foxglove.SceneEntityDeletion", {"timestamp": _TIME, "type": {"type": "integer"}, "id": _STR}
            )
        ),
        "entities": _arr(_ENTITY),
    },
    ["deletions", "entities"],
)

_JSON_TYPES = {
    "float": "number",
    "double": "number",
    "char": "string",
}


def mavlink_schema(msg_cls: Any) -> dict[str, Any]:
    """JSON Schema of a pymavlink message class (fields in wire order, units in descriptions)."""
    props: dict[str, Any] = {}
    units = getattr(msg_cls, "fieldunits_by_name", {}) or {}
    enums = getattr(msg_cls, "fieldenums_by_name", {}) or {}
    lengths = dict(zip(msg_cls.ordered_fieldnames, msg_cls.array_lengths, strict=True))
    for name, ftype in zip(msg_cls.fieldnames, msg_cls.fieldtypes, strict=True):
        alen = lengths.get(name, 0)
        jt = _JSON_TYPES.get(ftype, "integer")
        desc = " ".join(x for x in (units.get(name, ""), f"enum {enums[name]}" if name in enums else "") if x)
        if ftype == "char":
            p: dict[str, Any] = {"type": "string"}
        elif alen:
            p = {"type": "array", "items": {"type": jt}, "maxItems": alen}
        else:
            p = {"type": jt}
        if jt == "number" and not alen:
            p = {"type": ["number", "null"]}  # NaN is logged as null
        if desc:
            p["description"] = desc
        props[name] = p
    return {
        "title": f"mavlink.{msg_cls.msgname}",
        "description": f"MAVLink message {msg_cls.msgname} (id {msg_cls.id}) as received",
        "type": "object",
        "properties": props,
    }


def to_time(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, list):
        return [_clean(x) for x in v]
    if isinstance(v, bytes):
        return v.decode("latin-1")
    return v


# --------------------------------------------------------------------------- the writer
class McapLog:
    """Write the flight log.  Thread-compatible (one writer thread), closes cleanly on ``close()``.

    ``mavlink(uav, msg, t_ns)`` returns the decoded dict that it logged (the summary consumes the
    exact same values that a replay will decode).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_size: int = 512 * 1024,
        flush_every_s: float = 1.0,
        compression: str = "lz4",
    ):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._ctx = foxglove.Context()
        opts = MCAPWriteOptions(
            compression=MCAPCompression.Zstd if compression == "zstd" else MCAPCompression.Lz4,
            chunk_size=chunk_size,
            compression_threads=0,
            profile="",
        )
        self._writer = foxglove.open_mcap(
            str(self.path), allow_overwrite=True, context=self._ctx, writer_options=opts
        )
        self._channels: dict[str, foxglove.Channel] = {}
        self._mav: dict[tuple[int, type], foxglove.Channel] = {}
        self._fast: dict[tuple[int, Any], Any] = {}
        self._flush_every = flush_every_s
        self._last_flush = time.monotonic()
        self.messages = 0
        self.closed = False
        self._dumps = json.JSONEncoder(separators=(",", ":"), allow_nan=True).encode

    # ----------------------------------------------------------------- channels
    def channel(self, topic: str, schema: dict[str, Any]) -> foxglove.Channel:
        ch = self._channels.get(topic)
        if ch is None:
            fs = foxglove.Schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
            )
            ch = foxglove.Channel(topic, schema=fs, message_encoding="json", context=self._ctx)
            self._channels[topic] = ch
        return ch

    def write(self, topic: str, schema: dict[str, Any], data: dict[str, Any], t_ns: int) -> None:
        self.channel(topic, schema).log(self._dumps(data).encode(), log_time=int(t_ns))
        self.messages += 1
        self._maybe_flush()

    def mavlink(self, uav: int, msg: Any, t_ns: int) -> dict[str, Any]:
        """Log one pymavlink message object of UAV ``uav``; returns the dict as logged."""
        cls = type(msg)
        d = {n: getattr(msg, n) for n in cls.fieldnames}
        for k, v in d.items():
            if isinstance(v, bytes):
                d[k] = v.split(b"\0", 1)[0].decode("utf-8", "replace")
        return self.mavlink_dict(uav, cls, d, t_ns)

    def mavlink_dict(self, uav: int, cls: type, d: dict[str, Any], t_ns: int) -> dict[str, Any]:
        """Log the fields ``d`` of a message of pymavlink class ``cls``; returns the dict as logged
        (NaN / infinities become null)."""
        key = (uav, cls)
        ch = self._mav.get(key)
        if ch is None:
            ch = self.channel(f"/uav{uav}/mavlink/{cls.msgname}", mavlink_schema(cls))
            self._mav[key] = ch
        s = self._dumps(d)
        if "NaN" in s or "Infinity" in s:
            d = {k: _clean(v) for k, v in d.items()}
            s = self._dumps(d)
        ch.log(s.encode(), log_time=t_ns)
        self.messages += 1
        if self.messages & 255 == 0:
            self._maybe_flush()
        return d

    def mavlink_fast(self, uav: int, mt: Any, d: dict[str, Any], t_ns: int) -> None:
        """Log a message decoded by :mod:`missions.gcs` (``mt`` a ``MsgType`` with its generated
        ``to_json``); the hot path of a run: one JSON string, one native log call."""
        key = (uav, mt)
        log = self._fast.get(key)
        if log is None:
            ch = self.channel(f"/uav{uav}/mavlink/{mt.cls.msgname}", mavlink_schema(mt.cls))
            log = self._fast[key] = ch.base.log if hasattr(ch, "base") else ch.log
        log(mt.to_json(d).encode(), t_ns, None)
        self.messages += 1
        if self.messages & 1023 == 0:
            self._maybe_flush()

    # ----------------------------------------------------------------- foxglove types
    def location(self, uav: int, lat: float, lon: float, alt_amsl: float, t_ns: int, color=None) -> None:
        d = {
            "timestamp": to_time(t_ns),
            "frame_id": f"uav{uav}",
            "latitude": lat,
            "longitude": lon,
            "altitude": alt_amsl,
            "position_covariance": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
            "position_covariance_type": 1,
        }
        if color is not None:
            d["color"] = color
        self.write(f"/uav{uav}/location", LOCATION_FIX, d, t_ns)

    def transform(self, parent: str, child: str, xyz, quat, t_ns: int) -> None:
        d = {
            "timestamp": to_time(t_ns),
            "parent_frame_id": parent,
            "child_frame_id": child,
            "translation": {"x": xyz[0], "y": xyz[1], "z": xyz[2]},
            "rotation": {"x": quat[0], "y": quat[1], "z": quat[2], "w": quat[3]},
        }
        self.write("/tf", FRAME_TRANSFORM, d, t_ns)

    def scene(self, entities: list[dict[str, Any]], t_ns: int) -> None:
        self.write("/scene", SCENE_UPDATE, {"deletions": [], "entities": entities}, t_ns)

    def event(self, level: int, message: str, t_ns: int, name: str = "executor") -> None:
        """A ``foxglove.Log`` on ``/events`` (level 2 info, 3 warning, 4 error)."""
        d = {
            "timestamp": to_time(t_ns),
            "level": level,
            "message": message,
            "name": name,
            "file": "",
            "line": 0,
        }
        self.write("/events", LOG, d, t_ns)

    # ----------------------------------------------------------------- metadata
    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.write_metadata(name, {k: str(v) for k, v in data.items()})

    def attach(self, name: str, media_type: str, data: bytes, t_ns: int) -> None:
        self._writer.attach(
            log_time=int(t_ns), create_time=int(t_ns), name=name, media_type=media_type, data=data
        )

    # ----------------------------------------------------------------- lifetime
    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self._flush_every:
            self.flush()

    def flush(self) -> None:
        if not self.closed:
            self._writer.flush()
            self._last_flush = time.monotonic()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.close()

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def scene_entity(
    uav: int,
    xyz: tuple[float, float, float],
    level: int,
    coverage_radius_m: float,
    label: str,
    t_ns: int,
) -> dict[str, Any]:
    """One UAV in the 3D scene: a sphere at its position, its label, and (serving) its coverage disk."""
    colors = (
        {"r": 0.55, "g": 0.55, "b": 0.55, "a": 1.0},  # ground
        {"r": 0.15, "g": 0.55, "b": 1.0, "a": 1.0},  # serve
        {"r": 1.0, "g": 0.75, "b": 0.1, "a": 1.0},  # charge
        {"r": 0.9, "g": 0.2, "b": 0.9, "a": 1.0},  # in transit
    )
    c = colors[level if 0 <= level <= 2 else 3]
    ident = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    pos = {"x": xyz[0], "y": xyz[1], "z": xyz[2]}
    cyl = []
    if level == 1:
        cyl.append(
            {
                "pose": {"position": {"x": xyz[0], "y": xyz[1], "z": 0.5}, "orientation": ident},
                "size": {"x": 2 * coverage_radius_m, "y": 2 * coverage_radius_m, "z": 1.0},
                "bottom_scale": 1.0,
                "top_scale": 1.0,
                "color": {"r": 0.15, "g": 0.55, "b": 1.0, "a": 0.18},
            }
        )
    return {
        "timestamp": to_time(t_ns),
        "frame_id": "site",
        "id": f"uav{uav}",
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": "level", "value": str(level)}],
        "arrows": [],
        "cubes": [],
        "spheres": [
            {
                "pose": {"position": pos, "orientation": ident},
                "size": {"x": 40.0, "y": 40.0, "z": 40.0},
                "color": c,
            }
        ],
        "cylinders": cyl,
        "lines": [
            {
                "type": 0,
                "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": ident},
                "thickness": 2.0,
                "scale_invariant": True,
                "points": [{"x": xyz[0], "y": xyz[1], "z": 0.0}, pos],
                "color": {"r": c["r"], "g": c["g"], "b": c["b"], "a": 0.5},
                "colors": [],
                "indices": [],
            }
        ],
        "triangles": [],
        "texts": [
            {
                "pose": {"position": {"x": xyz[0], "y": xyz[1], "z": xyz[2] + 40.0}, "orientation": ident},
                "billboard": True,
                "font_size": 14.0,
                "scale_invariant": True,
                "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
                "text": label,
            }
        ],
        "models": [],
    }


# --------------------------------------------------------------------------- reading back
class LogReader:
    """One sequential pass over an MCAP log, tolerant of a truncated tail.

    ``records()`` yields ``(channel_id, log_time_ns, data)`` for each message in file order, and
    fills ``channels`` ({id: (topic, schema_name, schema_encoding, schema_bytes, message_encoding)}),
    ``metadata`` ({name: {k: v}}) and ``attachments`` ({name: bytes}) as it goes.  A file cut
    short (a killed run) ends at its last whole record; ``truncated`` then says why.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.channels: dict[int, tuple[str, str, str, bytes, str]] = {}
        self.schemas: dict[int, Any] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self.truncated: str | None = None
        self.complete = False
        self.messages = 0
        self.last_time_ns = 0

    def records(self):
        from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
        from mcap.stream_reader import StreamReader

        with open(self.path, "rb") as fh:
            reader = StreamReader(fh, record_size_limit=1 << 30)
            it = reader.records
            while True:
                try:
                    rec = next(it)
                except StopIteration:
                    break
                except Exception as err:
                    self.truncated = f"{type(err).__name__}: {err}".strip().rstrip(":")[:200]
                    break
                if isinstance(rec, Message):
                    self.messages += 1
                    if rec.log_time > self.last_time_ns:
                        self.last_time_ns = rec.log_time
                    yield rec.channel_id, rec.log_time, rec.data
                elif isinstance(rec, Channel):
                    sc = self.schemas.get(rec.schema_id)
                    self.channels[rec.id] = (
                        rec.topic,
                        sc.name if sc else "",
                        sc.encoding if sc else "",
                        sc.data if sc else b"",
                        rec.message_encoding,
                    )
                elif isinstance(rec, Schema):
                    self.schemas[rec.id] = rec
                elif isinstance(rec, Metadata):
                    self.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Attachment):
                    self.attachments[rec.name] = bytes(rec.data)
                elif isinstance(rec, Footer):
                    self.complete = True
