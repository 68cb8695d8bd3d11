"""A family of P3 scenarios: a base scenario and a range for each parameter drawn per day.

A family file (TOML)::

    format = "uav-twin.family/1"
    scenario = "paper"            # optional: the base scenario (a file or a shipped name)
    [range]
    capacity_wh = [400, 800]      # battery.capacity_wh, Wh
    weight_n = [40, 60]           # airframe.weight_n, N
    eta_c = [0.15, 0.30]          # solar.eta_c
    panel_area = [0.8, 1.5]       # solar.panel_area, m^2
    start_share = [0.5, 1.0]      # each UAV's battery at 00:00 / capacity
    p_min = [0.75, 0.95]          # service.p_min
    c_energy = [0.05, 0.5]        # service.c_energy, users/Wh
    n_uavs = [15, 24]             # fleet.n_uavs (integers)

A parameter the file does not range keeps the base scenario's value; every other scenario field is
the base scenario's.  A scenario is *inside* the family where every ranged parameter lies in its
range and every other field (the ``reward`` section aside: it only shapes training) equals the
base's.  Bad input (an unknown parameter, min > max, a bound outside the physical range) raises a
one-line :class:`FamilyError` naming it and the fix.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uav_twin.policies.common.config import flatten
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import Scenario, load_scenario

FAMILY_FORMAT = "uav-twin.family/1"
DEFAULT_FAMILY = Path(__file__).resolve().parents[1] / "data" / "family_default.toml"
#: the most UAVs a family may range over (the conditioned actor has one slot per UAV)
MAX_SLOTS = 64


@dataclass(frozen=True)
class Param:
    """A parameter a family may range: the scenario field it sets, its unit and physical bounds."""

    field: str  # dotted scenario field ('' for start_share, which sets battery.initial_wh)
    unit: str
    lo: float  # physical bounds (inclusive unless ``lo_open``)
    hi: float
    lo_open: bool = False
    integer: bool = False


PARAMS: dict[str, Param] = {
    "capacity_wh": Param("battery.capacity_wh", "Wh", 0.0, 1e5, lo_open=True),
    "weight_n": Param("airframe.weight_n", "N", 0.0, 1e4, lo_open=True),
    "eta_c": Param("solar.eta_c", "", 0.0, 1.0),
    "panel_area": Param("solar.panel_area", "m^2", 0.0, 100.0),
    "start_share": Param("", "of capacity", 0.0, 1.0),
    "p_min": Param("service.p_min", "", 0.0, 1.0, lo_open=True),
    "c_energy": Param("service.c_energy", "users/Wh", 0.0, 1e6),
    "n_uavs": Param("fleet.n_uavs", "", 1, MAX_SLOTS, integer=True),
}
_TOL = 1e-9


class FamilyError(UavTwinError):
    """A family file or range is invalid (one line naming it and the fix)."""


@dataclass(frozen=True)
class Family:
    """A base scenario and ``ranges[name] = (lo, hi)`` for parameters of :data:`PARAMS`."""

    base: Scenario
    ranges: tuple[tuple[str, float, float], ...]  # (name, lo, hi), in PARAMS order
    source: str = "family"

    def __post_init__(self) -> None:
        for name, lo, hi in self.ranges:
            check_range(name, lo, hi, self.source)

    def range(self, name: str) -> tuple[float, float]:
        """(lo, hi) of parameter ``name``; the base scenario's value twice where it is not ranged."""
        for n, lo, hi in self.ranges:
            if n == name:
                return lo, hi
        v = base_value(self.base, name)
        return v, v

    @property
    def n_max(self) -> int:
        """The largest fleet of the family: the conditioned actor's slot count."""
        return int(self.range("n_uavs")[1])

    def draw(self, rng: np.random.Generator) -> tuple[Scenario, NDArray[np.float64]]:
        """One member: (its scenario, each UAV's start battery, Wh), every parameter uniform in its
        range (n_uavs uniform over the integers); the scenario's ``battery.initial_wh`` is the mean
        start battery."""
        vals = {n: float(rng.uniform(lo, hi)) for n, lo, hi in self.ranges}
        if "n_uavs" in vals:
            lo, hi = self.range("n_uavs")
            vals["n_uavs"] = int(rng.integers(int(lo), int(hi) + 1))
        lo, hi = self.range("start_share")
        n = int(vals.get("n_uavs", self.base.fleet.n_uavs))
        cap = float(vals.get("capacity_wh", self.base.battery.capacity_wh))
        starts = rng.uniform(lo, hi, n) * cap
        return self.member(vals, float(starts.mean()) / cap), starts

    def member(self, values: dict[str, float], start_share: float | None = None) -> Scenario:
        """The base scenario with ``values`` (names of :data:`PARAMS`) set."""
        changes: dict[str, Any] = {}
        for name, v in values.items():
            p = PARAMS[name]
            if p.field:
                changes[p.field] = int(v) if p.integer else float(v)
        share = values.get("start_share", start_share)
        cap = float(changes.get("battery.capacity_wh", self.base.battery.capacity_wh))
        if share is None:
            share = base_value(self.base, "start_share")
        changes["battery.initial_wh"] = min(cap, float(share) * cap)
        return self.base.override(**changes)

    def outside(self, scenario: Scenario, start_wh: NDArray | None = None) -> list[str]:
        """What puts ``scenario`` (starting from ``start_wh`` [N] Wh, default its own) outside the
        family: ``'service.p_min 0.99 outside 0.75-0.95'`` per ranged parameter out of range, then
        ``'users.per_hour differs'`` per other field unlike the base's; empty: inside."""
        out = []
        for name in PARAMS:
            lo, hi = self.range(name)
            if name == "start_share":
                cap = scenario.battery.capacity_wh
                e = np.full(1, scenario.battery.initial_wh) if start_wh is None else np.asarray(start_wh)
                vs = [float(e.min()) / cap, float(e.max()) / cap]
                label = "start batteries / capacity"
            else:
                vs = [base_value(scenario, name)]
                label = PARAMS[name].field
            bad = [v for v in vs if v < lo - _TOL or v > hi + _TOL]
            if bad and lo == hi:
                out.append(f"{label} {bad[0]:g} != {lo:g} (fixed in the family)")
            elif bad:
                out.append(f"{label} {bad[0]:g} outside {lo:g}-{hi:g}")
        ranged = {PARAMS[n].field for n in PARAMS} | {"battery.initial_wh"}
        a, b = flatten(self.base.to_dict()), flatten(scenario.to_dict())
        for key in sorted(a):
            if key.split(".")[0] == "reward" or key in ranged or a[key] == b.get(key):
                continue
            x, y = a[key], b.get(key)
            out.append(f"{key} differs" if isinstance(x, list) else f"{key} {y} != {x}")
        return out

    def to_dict(self) -> dict[str, Any]:
        """The JSON form a model folder records (the base scenario in full)."""
        return {
            "format": FAMILY_FORMAT,
            "range": {n: [lo, hi] for n, lo, hi in self.ranges},
            "base": self.base.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Any, source: str = "family") -> Family:
        """From :meth:`to_dict`'s form (``base`` a scenario dict) or a file's (``scenario`` a path)."""
        if not isinstance(data, dict):
            raise FamilyError(f"{source}: expected a table with format = '{FAMILY_FORMAT}' and [range]")
        if data.get("format") != FAMILY_FORMAT:
            raise FamilyError(
                f"{source}: format must be '{FAMILY_FORMAT}', got {data.get('format')!r} "
                f'(start the file with format = "{FAMILY_FORMAT}")'
            )
        unknown = set(data) - {"format", "scenario", "base", "range"}
        if unknown:
            raise FamilyError(
                f"{source}: unknown key {sorted(unknown)[0]!r} (a family has format, scenario, [range])"
            )
        if "base" in data:
            base = Scenario.from_dict(data["base"], source=f"{source}: base")
        else:
            base = load_scenario(data.get("scenario"))
        rng = data.get("range", {})
        if not isinstance(rng, dict):
            raise FamilyError(f"{source}: [range] must be a table of name = [min, max]")
        ranges = []
        for name, pair in rng.items():
            if name not in PARAMS:
                raise FamilyError(f"{source}: range.{name}: unknown parameter (known: {', '.join(PARAMS)})")
            ok = isinstance(pair, list) and len(pair) == 2
            if not ok or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pair):
                raise FamilyError(f"{source}: range.{name}: expected [min, max] (two numbers), got {pair!r}")
            ranges.append((name, float(pair[0]), float(pair[1])))
        ranges.sort(key=lambda r: list(PARAMS).index(r[0]))
        fam = cls(base, tuple(ranges), source)
        fam.member({n: lo for n, lo, _ in ranges})  # the corners are scenarios (consistency checks)
        fam.member({n: hi for n, _, hi in ranges})
        return fam


def check_range(name: str, lo: float, hi: float, source: str = "family") -> None:
    """Raise a one-line :class:`FamilyError` where (lo, hi) is no range of parameter ``name``."""
    p = PARAMS[name]
    where = f"{source}: range.{name}"
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise FamilyError(f"{where}: expected finite numbers, got [{lo:g}, {hi:g}]")
    if lo > hi:
        raise FamilyError(f"{where}: min {lo:g} > max {hi:g} (write [{hi:g}, {lo:g}])")
    if p.integer and (lo != int(lo) or hi != int(hi)):
        raise FamilyError(f"{where}: expected whole numbers, got [{lo:g}, {hi:g}]")
    below = lo < p.lo or (p.lo_open and lo <= p.lo)
    if below or hi > p.hi:
        op = ">" if p.lo_open else ">="
        unit = f" {p.unit}" if p.unit else ""
        raise FamilyError(
            f"{where}: [{lo:g}, {hi:g}] outside the physical bounds (needs {op} {p.lo:g} and <= "
            f"{p.hi:g}{unit}); narrow the range"
        )


def base_value(scenario: Scenario, name: str) -> float:
    """The value of parameter ``name`` in ``scenario`` (start_share: initial_wh / capacity)."""
    if name == "start_share":
        return scenario.battery.initial_wh / scenario.battery.capacity_wh
    sec, _, key = PARAMS[name].field.partition(".")
    return float(getattr(getattr(scenario, sec), key))


def load_family(path: str | Path | None) -> Family:
    """A family file (TOML, or JSON by suffix); ``None``: the shipped default family."""
    p = DEFAULT_FAMILY if path is None else Path(path)
    if not p.is_file():
        raise FamilyError(
            f"{p}: family file not found (pass a .toml family file, e.g. {DEFAULT_FAMILY.name})"
        )
    text = p.read_text(encoding="utf-8", errors="replace")
    try:
        data = json.loads(text) if p.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as err:
        raise FamilyError(f"{p}: not valid TOML: {err}".splitlines()[0]) from None
    if isinstance(data.get("scenario"), str) and not Path(data["scenario"]).is_absolute():
        rel = p.parent / data["scenario"]
        if rel.is_file():
            data = {**data, "scenario": str(rel)}
    return Family.from_dict(data, source=str(p))


def with_reward(family: Family, **changes: Any) -> Family:
    """The family with its base scenario's fields overridden (e.g. ``reward.energy_weight``)."""
    return dataclasses.replace(family, base=family.base.override(**changes)) if changes else family
