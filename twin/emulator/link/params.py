"""The MAVLink parameter protocol of one vehicle: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET.

The table is the vehicle's (:class:`twin.emulator.params.ParamTable`: the personality's parameters with their
real names, types and defaults, then the read-only ``TWIN_*`` ones).  On the wire, integer parameters
travel as the personality does: PX4 puts the integer's bytes in the float field (bytewise), ignores
an integer sent with type REAL32 and answers a read of a parameter it does not have with PARAM_ERROR;
ArduPilot sends the value itself (C cast), echoes a set with the parameter's own type whatever type
was sent, and does not answer for a name or index it does not know.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from uav_twin.twin.emulator.link.telemetry import Telemetry
from uav_twin.twin.emulator.mavcodec import ENC
from uav_twin.twin.emulator.vehicle import SEV_WARNING, Vehicle

M = mavlink
_REAL32 = M.MAV_PARAM_TYPE_REAL32
_DOES_NOT_EXIST = 1  # MAV_PARAM_ERROR


class ParamProtocol:
    """The messages that read and write one vehicle's parameter table."""

    def __init__(self, vehicle: Vehicle, telemetry: Telemetry):
        self.v = vehicle
        self.telemetry = telemetry
        self.table = vehicle.params
        self.bytewise = vehicle.p.param_bytewise

    @property
    def names(self) -> list[str]:
        """The parameter names in PARAM_VALUE.param_index order."""
        return self.table.names

    def handlers(self) -> dict[str, Callable[[Any, tuple[int, int]], None]]:
        """The messages this protocol answers: MAVLink type name -> handler(msg, partner)."""
        return {
            "PARAM_REQUEST_LIST": self.on_request_list,
            "PARAM_REQUEST_READ": self.on_request_read,
            "PARAM_SET": self.on_set,
        }

    def _value(self, name: str, value: float | None = None, index: int | None = None) -> bytes:
        """PARAM_VALUE of ``name`` (its current value unless ``value``; its index unless ``index``)."""
        t = self.table
        spec = t.specs[name]
        v = t.get(name) if value is None else value
        if spec.ptype != _REAL32 and self.bytewise:
            v = struct.unpack("<f", struct.pack("<i", int(v)))[0]
        idx = t.names.index(name) if index is None else index
        return self.telemetry.w.frame(
            ENC["param_value"], name.encode(), float(v), spec.ptype, len(t.names), idx
        )

    def on_request_list(self, msg: Any, partner: tuple[int, int]) -> None:
        """Every parameter, in index order."""
        self.telemetry.queue.extend(self._value(n) for n in self.table.names)

    def on_request_read(self, msg: Any, partner: tuple[int, int]) -> None:
        """One parameter by index (param_index >= 0) or by name; an unknown one gets PARAM_ERROR
        DOES_NOT_EXIST (the name and index as asked) where the personality sends it, else nothing."""
        names = self.table.names
        name = _pname(msg.param_id)
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self.telemetry.queue.append(self._value(names[msg.param_index]))
                return
        elif name in self.table:
            self.telemetry.queue.append(self._value(name, index=self.v.p.read_by_name_index))
            return
        if self.v.p.unknown_read_error:
            self.telemetry.reply(
                "param_error", partner[0], partner[1], name.encode()[:16], msg.param_index, _DOES_NOT_EXIST
            )

    def on_set(self, msg: Any, partner: tuple[int, int]) -> None:
        """Write a parameter (non-finite values keep the old one); answer with its PARAM_VALUE, then
        those of the parameters the write clamped."""
        name = _pname(msg.param_id)
        tm = self.telemetry
        p = self.v.p
        if name not in self.table:
            if p.unknown_param_text:
                tm.say(SEV_WARNING, f"Unknown parameter {name}")
            return
        spec = self.table.specs[name]
        value = float(msg.param_value)
        if spec.ptype != _REAL32 and self.bytewise:
            if msg.param_type == _REAL32 and p.int_by_value_ignored:
                return  # PX4: an integer parameter sent as a float gets no answer
            if msg.param_type != _REAL32:
                value = float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
        if not spec.writable:
            tm.say(SEV_WARNING, f"Parameter {name} is read-only")
        for changed, v, _text in self.v.set_param(name, value):
            tm.queue.append(self._value(changed, v))


def _pname(raw: Any) -> str:
    """A param_id as str, up to its first NUL."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]
