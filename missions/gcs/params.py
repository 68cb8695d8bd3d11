"""The parameter protocol, ground-station side (mavlink.io "Parameter Protocol"): PARAM_SET -> the
vehicle's PARAM_VALUE echo (the value it now holds), PARAM_REQUEST_READ -> PARAM_VALUE.

A parameter's value travels in a float field.  Integer parameters are encoded either by value (a C
cast: ArduPilot, ``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST``) or bit for bit (the int32's bytes
in the float: PX4, ``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``); ``bytewise`` chooses.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uav_twin.missions.gcs.transaction import Transaction

_INT_TYPES = {
    mavlink.MAV_PARAM_TYPE_UINT8: "<B",
    mavlink.MAV_PARAM_TYPE_INT8: "<b",
    mavlink.MAV_PARAM_TYPE_UINT16: "<H",
    mavlink.MAV_PARAM_TYPE_INT16: "<h",
    mavlink.MAV_PARAM_TYPE_UINT32: "<I",
    mavlink.MAV_PARAM_TYPE_INT32: "<i",
}


def encode_param(value: float, ptype: int, bytewise: bool) -> float:
    """The float that carries ``value`` of type ``ptype`` (MAV_PARAM_TYPE) on the wire."""
    fmt = _INT_TYPES.get(ptype)
    if fmt is None or not bytewise:
        return float(value)
    raw = struct.pack(fmt, round(value))
    return struct.unpack("<f", raw.ljust(4, b"\0"))[0]


def decode_param(wire: float, ptype: int, bytewise: bool) -> float:
    """The value a PARAM_VALUE's float ``wire`` of type ``ptype`` carries."""
    fmt = _INT_TYPES.get(ptype)
    if fmt is None or not bytewise:
        return float(wire)
    raw = struct.pack("<f", wire)
    return float(struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0])


def _name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.split(b"\0", 1)[0].decode("ascii", "replace")
    return str(raw).split("\0", 1)[0]


@dataclass
class ParamRead(Transaction):
    """Read one parameter by name: ``value`` and ``ptype`` once done."""

    name: str = ""
    bytewise: bool = False
    value: float = math.nan
    ptype: int = 0

    def start(self) -> None:
        self.resend()
        self._arm()

    def resend(self) -> None:
        self.link.send(
            mavlink.MAVLink_param_request_read_message(
                self.link.sysid, self.link.compid, self.name.encode("ascii"), -1
            )
        )

    def on_message(self, msg: Any) -> None:
        if msg.get_type() == "PARAM_VALUE" and _name(msg.param_id) == self.name:
            self.ptype = int(msg.param_type)
            self.value = decode_param(msg.param_value, self.ptype, self.bytewise)
            self._answered(rearm=False)
            self.done = True

    def retry_stage(self) -> str:
        return f"parameter read {self.name}"

    def timeout_reason(self) -> str:
        return f"parameter {self.name} not read ({self.retries_text()})"


@dataclass
class ParamSet(Transaction):
    """Set one parameter and wait for the vehicle's echo; ``value`` is what the vehicle then holds.

    ``ptype`` is the parameter's type (MAV_PARAM_TYPE) as the vehicle declares it: read it first
    (:class:`ParamRead`) when it is not known, since a vehicle refuses or misreads another type."""

    name: str = ""
    want: float = 0.0
    ptype: int = mavlink.MAV_PARAM_TYPE_REAL32
    bytewise: bool = False
    value: float = math.nan

    def start(self) -> None:
        self.resend()
        self._arm()

    def resend(self) -> None:
        self.link.send(
            mavlink.MAVLink_param_set_message(
                self.link.sysid,
                self.link.compid,
                self.name.encode("ascii"),
                encode_param(self.want, self.ptype, self.bytewise),
                self.ptype,
            )
        )

    def on_message(self, msg: Any) -> None:
        if msg.get_type() == "PARAM_VALUE" and _name(msg.param_id) == self.name:
            self.value = decode_param(msg.param_value, int(msg.param_type), self.bytewise)
            self._answered(rearm=False)
            self.done = True

    def retry_stage(self) -> str:
        return f"parameter set {self.name}"

    def timeout_reason(self) -> str:
        return f"parameter {self.name} not acknowledged ({self.retries_text()})"
