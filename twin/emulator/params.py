"""The vehicle's parameter table: the personality's parameters (real names, types, defaults) and the
twin's read-only ``TWIN_*`` parameters that publish the physical model.

Values are kept in the autopilot's own units (cm/s for ArduPilot's speeds); :meth:`ParamTable.si`
gives them in SI units.  :meth:`ParamTable.set` stores a value the way the autopilot does: integers
are truncated toward zero and clamped to their type's range (ArduPilot's C cast), and PX4's speed
limits revert a speed set above its limit (:class:`~twin.emulator.personality.Clamp`).  Encoding on the wire
(bytewise or by value) is the link's business (:mod:`twin.emulator.link.params`).
"""

from __future__ import annotations

import math

from uav_twin.twin.emulator.personality import INT8, INT16, INT32, REAL32, ParamSpec, Personality
from uav_twin.twin.model import physics as ph
from uav_twin.twin.model.scenario import Scenario

_INT_RANGE = {INT8: (-128, 127), INT16: (-32768, 32767), INT32: (-(2**31), 2**31 - 1)}

#: (name, value, STATUSTEXT or "") of each PARAM_VALUE a set sends, in order
Change = tuple[str, float, str]


def twin_specs(s: Scenario, home_east_m: float) -> tuple[ParamSpec, ...]:
    """The read-only TWIN_* parameters: speeds m/s, capacity Wh, levels m, powers W, weight N,
    panel m², efficiency, home east m."""
    af = s.airframe
    values = {
        "TWIN_V_LV": af.v_lv,
        "TWIN_V_UP": af.v_up,
        "TWIN_V_DN": af.v_dn,
        "TWIN_CAP_WH": s.battery.capacity_wh,
        "TWIN_H_GND": s.levels.ground,
        "TWIN_H_SRV": s.levels.serve,
        "TWIN_H_CHG": s.levels.charge,
        "TWIN_P_HOVER": ph.hover_power(s),
        "TWIN_P_CLIMB": ph.climb_power(s),
        "TWIN_P_DESC": ph.descent_power(s),
        "TWIN_P_LEVEL": float(ph.total_power(s, af.v_lv, 0.0)),
        "TWIN_WEIGHT_N": af.weight_n,
        "TWIN_PANEL_M2": s.solar.panel_area,
        "TWIN_ETA_C": s.solar.eta_c,
        "TWIN_HOME_E": home_east_m,
    }
    return tuple(ParamSpec(k, REAL32, float(v), writable=False) for k, v in values.items())


class ParamTable:
    """Name -> value of one vehicle's parameters, in index order (the personality's first)."""

    def __init__(self, p: Personality, s: Scenario, home_east_m: float):
        self.personality = p
        af = s.airframe
        speeds = {"v_up": af.v_up, "v_dn": af.v_dn, "v_lv": af.v_lv}
        self.specs: dict[str, ParamSpec] = {}
        self.values: dict[str, float] = {}
        for spec in (*p.params, *twin_specs(s, home_east_m)):
            v = spec.default
            if spec.speed:
                v = max(spec.floor, speeds[spec.speed] * spec.scale)
            self.specs[spec.name] = spec
            self.values[spec.name] = _stored(spec, v)
        self.names = list(self.specs)  # PARAM_VALUE.param_index order
        self.version = 0  # bumped by every change that took

    def __contains__(self, name: str) -> bool:
        return name in self.specs

    def get(self, name: str, default: float = 0.0) -> float:
        """The value of ``name`` in the autopilot's unit (``default`` when the table has no such)."""
        return self.values.get(name, default)

    def si(self, name: str, default: float = 0.0) -> float:
        """The value of ``name`` in SI units (m/s, m, s), or ``default`` when there is none."""
        spec = self.specs.get(name)
        return default if spec is None else self.values[name] / spec.scale

    def set(self, name: str, value: float) -> list[Change]:
        """Store ``value`` (a number; non-finite ones and read-only parameters keep the value) and
        return the PARAM_VALUEs the autopilot sends: the echo, then each clamp it applied."""
        spec = self.specs[name]
        if spec.writable and math.isfinite(value):
            self.values[name] = _stored(spec, value)
            self.version += 1
        out: list[Change] = [(name, self.values[name], "")]
        for c in self.personality.clamps:
            if name in (c.name, c.limit) and self.values[c.name] > self.values[c.limit]:
                self.values[c.name] = self.values[c.limit]
                out.append((c.name, self.values[c.name], c.text))
        return out


def _stored(spec: ParamSpec, value: float) -> float:
    """``value`` as the parameter's type holds it (integers: truncated, clamped to the type)."""
    rng = _INT_RANGE.get(spec.ptype)
    if rng is None:
        return float(value)
    lo, hi = rng
    return float(min(hi, max(lo, math.trunc(value))))
