"""P2's result: per hour, users served by M serving UAVs and where those M UAVs hover.

File format ``uav-twin.mapping/1`` (JSON)::

    {"format": "uav-twin.mapping/1",
     "total_users":  [T],                 # users present in hour t
     "served_users": [[N+1] x T],         # users served in hour t by m = 0..N UAVs
     "waypoints":    [[[[x, y] x m] for m in 0..N] x T],   # metres east/north of origin
     "meta": {...}}                       # free-form: method, seed, timings

Planners (``policies``) produce and consume it; plans (``missions.plan``) carry it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uav_twin.twin.model.errors import PlanError
from uav_twin.twin.model.io import atomic_write_text

MAPPING_FORMAT = "uav-twin.mapping/1"


@dataclass(frozen=True)
class ServiceMap:
    total_users: tuple[int, ...]
    served_users: tuple[tuple[float, ...], ...]  # [T][N+1]
    waypoints: tuple[tuple[tuple[tuple[float, float], ...], ...], ...]  # [T][m][m][2]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_hours(self) -> int:
        return len(self.total_users)

    @property
    def max_uavs(self) -> int:
        return len(self.served_users[0]) - 1 if self.served_users else 0

    def over_hours(self, n_hours: int) -> ServiceMap:
        """The mapping for a horizon of ``n_hours``: a one-day (24-hour) mapping repeats every day."""
        if n_hours <= self.n_hours:
            return self
        if self.n_hours != 24:
            raise PlanError(
                "mapping",
                [f"has {self.n_hours} hours, the horizon {n_hours}: give a 24-hour mapping (repeated "
                 f"each day) or one for all {n_hours} hours ('uav-twin p2' on the multi-day scenario)"],
            )  # fmt: skip
        days = -(-n_hours // 24)
        cut = slice(0, n_hours)
        return ServiceMap(
            total_users=(self.total_users * days)[cut],
            served_users=(self.served_users * days)[cut],
            waypoints=(self.waypoints * days)[cut],
            meta={**self.meta, "repeated_daily": True},
        )

    def served_array(self) -> np.ndarray:
        return np.asarray(self.served_users, dtype=float)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": MAPPING_FORMAT,
            "total_users": list(self.total_users),
            "served_users": [list(r) for r in self.served_users],
            "waypoints": [[[list(p) for p in pts] for pts in hour] for hour in self.waypoints],
            "meta": self.meta,
        }

    @classmethod
    def from_dict(cls, data: Any, source: str = "mapping") -> ServiceMap:
        problems = validate_mapping_dict(data)
        if problems:
            raise PlanError(source, problems)
        return cls(
            total_users=tuple(int(v) for v in data["total_users"]),
            served_users=tuple(tuple(float(v) for v in row) for row in data["served_users"]),
            waypoints=tuple(
                tuple(tuple((float(p[0]), float(p[1])) for p in pts) for pts in hour)
                for hour in data["waypoints"]
            ),
            meta=dict(data.get("meta", {})),
        )

    def save(self, path: str | Path) -> None:
        atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def validate_mapping_dict(data: Any, prefix: str = "") -> list[str]:
    """Every problem of a mapping document (empty list when valid)."""
    if not isinstance(data, dict):
        return ["expected a JSON object"]
    out: list[str] = []
    if prefix == "" and data.get("format") != MAPPING_FORMAT:
        out.append(f"format: expected '{MAPPING_FORMAT}', got {data.get('format')!r}")
    tot = data.get("total_users")
    srv = data.get("served_users")
    wps = data.get("waypoints")
    if not isinstance(tot, list) or not tot or not all(_num(v) and v >= 0 for v in tot):
        out.append(f"{prefix}total_users: expected a list of user counts >= 0, one per hour")
        return out
    T = len(tot)
    if not isinstance(srv, list) or len(srv) != T:
        out.append(f"{prefix}served_users: expected {T} rows (one per hour)")
        return out
    width = None
    for t, row in enumerate(srv):
        if not isinstance(row, list) or not row or not all(_num(v) and v >= 0 for v in row):
            out.append(f"{prefix}served_users[{t}]: expected a list of counts >= 0 for m = 0..N")
            continue
        width = width or len(row)
        if len(row) != width:
            out.append(f"{prefix}served_users[{t}]: has {len(row)} entries, row 0 has {width}")
        if any(v > tot[t] + 1e-9 for v in row):
            out.append(f"{prefix}served_users[{t}]: serves more users than total_users[{t}] = {tot[t]}")
        if row[0] != 0:
            out.append(f"{prefix}served_users[{t}][0]: no serving UAV must serve 0 users, got {row[0]}")
    if not isinstance(wps, list) or len(wps) != T:
        out.append(f"{prefix}waypoints: expected {T} hours of waypoint lists")
        return out
    for t, hour in enumerate(wps):
        if not isinstance(hour, list) or (width and len(hour) != width):
            out.append(f"{prefix}waypoints[{t}]: expected {width} lists (for m = 0..N)")
            continue
        for m, pts in enumerate(hour):
            if not isinstance(pts, list) or len(pts) != m:
                out.append(f"{prefix}waypoints[{t}][{m}]: expected {m} [x, y] points")
                continue
            if not all(isinstance(p, list) and len(p) == 2 and all(_num(c) for c in p) for p in pts):
                out.append(f"{prefix}waypoints[{t}][{m}]: each point must be [x, y] in metres")
    return out


def load_mapping(path: str | Path) -> ServiceMap:
    p = Path(path)
    if not p.is_file():
        raise PlanError(str(p), ["mapping file not found (run 'uav-twin p2 --out FILE' to make one)"])
    try:
        data = json.loads(p.read_text(encoding="utf-8", errors="replace"))
    except json.JSONDecodeError as err:
        raise PlanError(str(p), [f"not valid JSON: {err}"]) from None
    return ServiceMap.from_dict(data, source=str(p))
