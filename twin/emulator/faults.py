"""Scheduled vehicle faults for the twin (``--fault``), and the CLI's index lists.

A fault spec names one vehicle (0-based index: vehicle ``i`` has sysid ``i+1``), a simulated
time of day and one fault::

    uav=2,at=10:30,battery=0.5     # capacity (and stored energy) drop to 50 % at 10:30
    uav=0,at=13:00:00,battery=off  # the battery fails at 13:00: failsafe landing
    uav=1,at=9.25,motor=off        # from 09:15 the UAV cannot climb (climbs refused, altitude kept)
    uav=1,at=15:00,motor=ok        # ... and can again from 15:00

``at`` is ``HH:MM[:SS]`` or decimal hours since 00:00 UTC of the scenario date (may pass 24 h).
``battery`` takes ``off`` or the capacity left as a fraction in (0, 1] or a percentage (``50%``).
The same faults can be injected over MAVLink with MAV_CMD_INJECT_FAILURE (see docs/twin.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from uav_twin.twin.model.errors import UavTwinError

KINDS = ("battery_off", "capacity", "motor_off", "motor_ok")


@dataclass(frozen=True)
class VehicleFault:
    uav: int  # 0-based vehicle index (sysid - 1)
    at_s: float  # simulated s since 00:00 UTC of the scenario date
    kind: str  # one of KINDS
    value: float = 0.0  # capacity left (0, 1] for "capacity"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise UavTwinError(f"fault kind {self.kind!r}: expected one of {', '.join(KINDS)}")
        if not (math.isfinite(self.at_s) and self.at_s >= 0.0):
            raise UavTwinError(f"fault at={self.at_s}: must be a time >= 00:00")
        if self.kind == "capacity" and not 0.0 < self.value <= 1.0:
            raise UavTwinError(f"fault battery={self.value:g}: capacity left must be in (0, 1] (or 1%..100%)")

    @classmethod
    def parse(cls, spec: str) -> VehicleFault:
        """``"uav=2,at=10:30,battery=0.5"``; raises UavTwinError naming the bad part."""
        fields: dict[str, str] = {}
        for part in filter(None, (p.strip() for p in spec.split(","))):
            key, sep, value = part.partition("=")
            key = key.strip()
            if not sep or key not in ("uav", "at", "battery", "motor"):
                raise UavTwinError(
                    f"--fault '{spec}': '{part}' is not NAME=VALUE with NAME in uav, at, battery, motor"
                )
            if key in fields:
                raise UavTwinError(f"--fault '{spec}': {key} given twice")
            fields[key] = value.strip()
        for need in ("uav", "at"):
            if need not in fields:
                raise UavTwinError(f"--fault '{spec}': needs {need}= (e.g. uav=2,at=10:30,battery=0.5)")
        kinds = [k for k in ("battery", "motor") if k in fields]
        if len(kinds) != 1:
            raise UavTwinError(f"--fault '{spec}': give exactly one of battery=OFF|FRACTION, motor=off|ok")
        try:
            uav = int(fields["uav"])
        except ValueError:
            raise UavTwinError(f"--fault '{spec}': uav={fields['uav']!r} is not a vehicle index") from None
        if uav < 0:
            raise UavTwinError(f"--fault '{spec}': uav is a 0-based index, got {uav}")
        at_s = parse_time_of_day(fields["at"], spec)
        if kinds[0] == "motor":
            v = fields["motor"].lower()
            if v not in ("off", "ok"):
                raise UavTwinError(f"--fault '{spec}': motor= takes off or ok, got {fields['motor']!r}")
            return cls(uav, at_s, f"motor_{v}")
        v = fields["battery"].lower()
        if v == "off":
            return cls(uav, at_s, "battery_off")
        try:
            frac = float(v[:-1]) / 100.0 if v.endswith("%") else float(v)
        except ValueError:
            raise UavTwinError(
                f"--fault '{spec}': battery= takes off, a fraction in (0, 1] or a percentage, got {v!r}"
            ) from None
        return cls(uav, at_s, "capacity", frac)


def parse_time_of_day(text: str, spec: str = "") -> float:
    """``HH:MM[:SS]`` or decimal hours -> simulated seconds."""
    where = f"--fault '{spec}': " if spec else ""
    try:
        if ":" in text:
            parts = [float(x) for x in text.split(":")]
            if len(parts) not in (2, 3) or not all(0 <= x < 60 for x in parts[1:]) or parts[0] < 0:
                raise ValueError
            h, m, sec = [*parts, 0.0][:3]
            return h * 3600.0 + m * 60.0 + sec
        hours = float(text)
        if not (math.isfinite(hours) and hours >= 0):
            raise ValueError
        return hours * 3600.0
    except ValueError:
        raise UavTwinError(f"{where}at={text!r}: expected HH:MM[:SS] or decimal hours >= 0") from None


def parse_index_list(text: str, flag: str) -> set[int]:
    """``"0,2"`` -> {0, 2} (0-based vehicle indices) for ``--faulty-uavs`` / ``--unsigned-uavs``."""
    out: set[int] = set()
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            i = int(part)
        except ValueError:
            raise UavTwinError(f"{flag} {text}: {part!r} is not a 0-based vehicle index") from None
        if i < 0:
            raise UavTwinError(f"{flag} {text}: indices are 0-based, got {i}")
        out.add(i)
    return out


def apply_clouds(base: tuple[float, ...], n_hours: int, specs: list[str]) -> tuple[float, ...]:
    """``--cloud 11-14=0.3`` (hours 11, 12, 13 harvest 30 %) or ``--cloud 12=0`` on top of the
    scenario's ``solar.cloud_factor`` (``base``, empty = clear sky); returns the n_hours factors."""
    cf = list(base) if base else [1.0] * n_hours
    for spec in specs:
        hours, sep, value = spec.partition("=")
        try:
            f = float(value)
            lo_s, dash, hi_s = hours.partition("-")
            lo = int(lo_s)
            hi = int(hi_s) if dash else lo + 1
        except ValueError:
            raise UavTwinError(
                f"--cloud '{spec}': expected H1-H2=FACTOR (hours H1..H2-1) or H=FACTOR, e.g. 11-14=0.3"
            ) from None
        if not sep or not 0.0 <= f <= 1.0 or not math.isfinite(f):
            raise UavTwinError(f"--cloud '{spec}': the factor must be in [0, 1]")
        if not 0 <= lo < hi <= n_hours:
            raise UavTwinError(f"--cloud '{spec}': hours must lie in 0..{n_hours} with H1 < H2")
        for h in range(lo, hi):
            cf[h] = f
    return tuple(cf)
