"""The MAVLink parameter protocol of one vehicle: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET.

Two parameters can be written: ``MIS_TAKEOFF_ALT`` (m above the ground, what takeoff climbs to when
no altitude is given) and ``SYS_FAILURE_EN`` (INT32; 1 lets MAV_CMD_INJECT_FAILURE act, the twin's
default since it is made for fault tests).  The ``TWIN_*`` parameters publish the physical model
read-only: setting one answers with the unchanged value and a STATUSTEXT.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from uav_twin.twin import physics as ph
from uav_twin.twin.link.streams import Telemetry
from uav_twin.twin.mavcodec import ENC
from uav_twin.twin.vehicle import SEV_WARNING, Vehicle

M = mavlink


class ParamProtocol:
    """The parameter table of one vehicle and the messages that read and write it."""

    def __init__(self, vehicle: Vehicle, telemetry: Telemetry):
        self.v = vehicle
        self.telemetry = telemetry
        self.failure_enabled = 1  # SYS_FAILURE_EN (PX4's default is 0; the twin is for fault tests)
        self.table = self._make_table()  # name -> (value, writable)
        self.names = list(self.table)  # in PARAM_VALUE param_index order

    def handlers(self) -> dict[str, Callable[[Any, tuple[int, int]], None]]:
        """The messages this protocol answers: MAVLink type name -> handler(msg, partner)."""
        return {
            "PARAM_REQUEST_LIST": self.on_request_list,
            "PARAM_REQUEST_READ": self.on_request_read,
            "PARAM_SET": self.on_set,
        }

    def _make_table(self) -> dict[str, tuple[float, bool]]:
        """Speeds m/s, capacity Wh, levels m, powers W, weight N, panel m², efficiency, home east m."""
        s = self.v.s
        af = s.airframe
        return {
            "MIS_TAKEOFF_ALT": (self.v.takeoff_alt, True),
            "SYS_FAILURE_EN": (1.0, True),
            "TWIN_V_LV": (af.v_lv, False),
            "TWIN_V_UP": (af.v_up, False),
            "TWIN_V_DN": (af.v_dn, False),
            "TWIN_CAP_WH": (s.battery.capacity_wh, False),
            "TWIN_H_GND": (s.levels.ground, False),
            "TWIN_H_SRV": (s.levels.serve, False),
            "TWIN_H_CHG": (s.levels.charge, False),
            "TWIN_P_HOVER": (ph.hover_power(s), False),
            "TWIN_P_CLIMB": (ph.climb_power(s), False),
            "TWIN_P_DESC": (ph.descent_power(s), False),
            "TWIN_P_LEVEL": (float(ph.total_power(s, af.v_lv, 0.0)), False),
            "TWIN_WEIGHT_N": (af.weight_n, False),
            "TWIN_PANEL_M2": (s.solar.panel_area, False),
            "TWIN_ETA_C": (s.solar.eta_c, False),
            "TWIN_HOME_E": (self.v.home[0], False),
        }

    def _value(self, name: str) -> bytes:
        """PARAM_VALUE of ``name``, with its current value."""
        value, _rw = self.table[name]
        ptype = M.MAV_PARAM_TYPE_REAL32
        if name == "MIS_TAKEOFF_ALT":
            value = self.v.takeoff_alt
        elif name == "SYS_FAILURE_EN":  # INT32, bytes of the int in the float field (as PX4)
            ptype = M.MAV_PARAM_TYPE_INT32
            value = struct.unpack("<f", struct.pack("<i", self.failure_enabled))[0]
        idx = self.names.index(name)
        return self.telemetry.w.frame(
            ENC["param_value"], name.encode(), float(value), ptype, len(self.table), idx
        )

    def on_request_list(self, msg: Any, partner: tuple[int, int]) -> None:
        """Every parameter, in index order."""
        self.telemetry.queue.extend(self._value(n) for n in self.names)

    def on_request_read(self, msg: Any, partner: tuple[int, int]) -> None:
        """One parameter by index (param_index >= 0) or by name; unknown ones get no answer."""
        name = _pname(msg.param_id)
        if msg.param_index >= 0:
            if msg.param_index < len(self.names):
                self.telemetry.queue.append(self._value(self.names[msg.param_index]))
            return
        if name in self.table:
            self.telemetry.queue.append(self._value(name))

    def on_set(self, msg: Any, partner: tuple[int, int]) -> None:
        """Write a writable parameter (non-finite values are ignored); answer with its value."""
        name = _pname(msg.param_id)
        tm = self.telemetry
        if name not in self.table:
            tm.say(SEV_WARNING, f"Unknown parameter {name}")
            return
        _value, rw = self.table[name]
        if rw and math.isfinite(msg.param_value):
            if name == "MIS_TAKEOFF_ALT":
                self.v.takeoff_alt = max(0.0, float(msg.param_value))
            elif name == "SYS_FAILURE_EN":
                if msg.param_type == M.MAV_PARAM_TYPE_REAL32:
                    iv = round(msg.param_value)
                else:
                    iv = struct.unpack("<i", struct.pack("<f", msg.param_value))[0]
                self.failure_enabled = 1 if iv == 1 else 0
        elif not rw:
            tm.say(SEV_WARNING, f"Parameter {name} is read-only")
        tm.queue.append(self._value(name))


def _pname(raw: Any) -> str:
    """A param_id as str, up to its first NUL."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]
