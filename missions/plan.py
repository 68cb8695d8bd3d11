"""The plan document, ``"format": "uav-twin.plan/1"`` (schema: ``missions/plan.schema.json``).

A plan holds the scenario it was made for, the hourly schedule (hours x N actions: 0 ground,
1 serve, 2 charge), P2's mapping for the hours (total users, users served by m UAVs, the
waypoints of each hour's serving UAVs), the local origin, and the predicted outcome from
:func:`twin.model.evaluate.evaluate`.  Loading checks everything and reports every problem;
writing is atomic.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from uav_twin.twin.model.errors import PlanError, ScenarioError
from uav_twin.twin.model.evaluate import Evaluation, evaluate
from uav_twin.twin.model.io import atomic_write_text
from uav_twin.twin.model.mapping import ServiceMap
from uav_twin.twin.model.physics import SERVE
from uav_twin.twin.model.scenario import Scenario

PLAN_FORMAT = "uav-twin.plan/1"


@dataclass(frozen=True)
class Plan:
    scenario: Scenario
    schedule: tuple[tuple[int, ...], ...]  # [T][N]
    total_users: tuple[float, ...]  # [T]
    served_users: tuple[tuple[float, ...], ...]  # [T][N+1]
    waypoints: tuple[tuple[tuple[float, float], ...], ...]  # [T][serving][2]
    origin: tuple[float, float, float]  # lat deg, lon deg, ground alt AMSL m
    predicted: dict[str, Any] = field(default_factory=dict)
    generator: dict[str, Any] = field(default_factory=dict)
    created: str = ""
    mapping_waypoints: tuple | None = None
    initial_battery_wh: tuple[float, ...] | None = None  # [N] Wh at 00:00 (None: the scenario's)

    @property
    def n_hours(self) -> int:
        return len(self.schedule)

    @property
    def n_uavs(self) -> int:
        return len(self.schedule[0])

    def schedule_array(self) -> np.ndarray:
        return np.asarray(self.schedule, dtype=np.int64)

    def start_batteries(self) -> list[float]:
        """[N] each UAV's battery when the plan starts (00:00, on the ground), Wh."""
        if self.initial_battery_wh is not None:
            return [float(v) for v in self.initial_battery_wh]
        return [float(self.scenario.battery.initial_wh)] * self.n_uavs

    @property
    def periodic(self) -> bool:
        """A steady-state day: it ends at least as full as it starts, so it can be flown again."""
        return bool(self.generator.get("periodic"))

    def evaluate(self) -> Evaluation:
        """Score the schedule with the one evaluator, level legs to the P2 positions included."""
        return evaluate(
            self.scenario,
            self.schedule_array(),
            self.served_users,
            self.total_users,
            initial_wh=self.start_batteries(),
            level_m=level_distances(self.scenario, self.schedule, self.waypoints),
        )

    def next_day(self, end_wh: Any) -> Plan:
        """Tomorrow's plan of a steady-state day, flown from the batteries ``end_wh`` [N] (Wh) each
        UAV ended today with: the j-th fullest UAV takes the plan of the j-th fullest start
        (:func:`twin.model.evaluate.next_day_order`); each hour's waypoints go, as always, to its serving
        UAVs in index order."""
        from uav_twin.twin.model.evaluate import next_day_order

        end = [float(v) for v in np.asarray(end_wh, dtype=float)]
        if len(end) != self.n_uavs:
            raise PlanError("next day", [f"expected {self.n_uavs} end batteries, got {len(end)}"])
        roles = next_day_order(self.start_batteries(), end)
        sched = tuple(tuple(row[j] for j in roles) for row in self.schedule)
        nxt = dataclasses.replace(self, schedule=sched, initial_battery_wh=tuple(end), created=_now())
        return dataclasses.replace(nxt, predicted=nxt.evaluate().to_predicted())

    def serving_position(self, hour: int, uav: int) -> tuple[float, float] | None:
        """(x, y) m east/north of origin of ``uav`` if it serves in ``hour``, else None.

        The k-th serving UAV (in index order) takes the hour's k-th waypoint.
        """
        row = self.schedule[hour]
        if row[uav] != SERVE:
            return None
        k = sum(1 for i in range(uav) if row[i] == SERVE)
        return self.waypoints[hour][k]

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "format": PLAN_FORMAT,
            "created": self.created or _now(),
            "generator": self.generator,
            "scenario": self.scenario.to_dict(),
            "origin": {"lat": self.origin[0], "lon": self.origin[1], "alt": self.origin[2]},
            "schedule": [list(r) for r in self.schedule],
            "initial_battery_wh": self.start_batteries(),
            "total_users": list(self.total_users),
            "served_users": [list(r) for r in self.served_users],
            "waypoints": [[list(p) for p in hour] for hour in self.waypoints],
            "predicted": self.predicted,
        }
        if self.mapping_waypoints is not None:
            out["mapping_waypoints"] = self.mapping_waypoints
        return out

    def save(self, path: str | Path) -> None:
        """Write atomically (temp file, then rename)."""
        atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")


def level_distances(scenario: Scenario, schedule: Any, waypoints: Any) -> np.ndarray:
    """[T, N] metres each UAV flies level (at the serving altitude) in each hour.

    Each UAV starts at its home; serving takes it to its P2 waypoint (the k-th serving UAV of the
    hour takes the hour's k-th waypoint); charging and landing are straight up or down.
    """
    sched = np.asarray(schedule, dtype=np.int64)
    T, N = sched.shape
    pos = np.array([scenario.home_xy(i) for i in range(N)], dtype=float)
    out = np.zeros((T, N))
    for t in range(T):
        serving = np.flatnonzero(sched[t] == SERVE)
        if serving.size == 0:
            continue
        target = np.asarray(waypoints[t], dtype=float).reshape(-1, 2)[: serving.size]
        out[t, serving] = np.hypot(*(target - pos[serving]).T)
        pos[serving] = target
    return out


def _now() -> str:
    return dt.datetime.now(dt.UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")


def make_plan(
    scenario: Scenario,
    mapping: ServiceMap,
    schedule: Any,
    generator: dict[str, Any] | None = None,
    initial_wh: Any = None,
) -> Plan:
    """Assemble a plan from a schedule [T][N] and a P2 mapping, with its prediction; ``initial_wh``
    [N]: each UAV's battery at 00:00, Wh (None: the scenario's ``battery.initial_wh``)."""
    sched = np.asarray(schedule, dtype=np.int64)
    T, N = sched.shape
    if mapping.n_hours == 24 < T:
        mapping = mapping.over_hours(T)  # a one-day mapping repeats each day
    if mapping.n_hours < T:
        raise PlanError("plan", [f"mapping has {mapping.n_hours} hours, schedule has {T}"])
    M = min(N, mapping.max_uavs)  # a larger fleet's other UAVs are spares
    served = [
        list(mapping.served_users[t][: M + 1]) + [mapping.served_users[t][M]] * (N - M) for t in range(T)
    ]
    wps = []
    for t in range(T):
        m = int((sched[t] == SERVE).sum())
        if m > M:
            raise PlanError("plan", [f"hour {t}: {m} UAVs serve, the mapping places at most {M}"])
        wps.append(tuple(tuple(p) for p in mapping.waypoints[t][m]))
    e0 = None if initial_wh is None else tuple(float(v) for v in np.asarray(initial_wh, dtype=float))
    if e0 is not None and len(e0) != N:
        raise PlanError("plan", [f"initial_wh: expected {N} batteries, got {len(e0)}"])
    ev = evaluate(
        scenario,
        sched,
        served,
        mapping.total_users[:T],
        initial_wh=e0,
        level_m=level_distances(scenario, sched, wps),
    )
    s = scenario.site
    return Plan(
        scenario=scenario,
        schedule=tuple(tuple(int(a) for a in r) for r in sched),
        total_users=tuple(float(v) for v in mapping.total_users[:T]),
        served_users=tuple(tuple(float(v) for v in r) for r in served),
        waypoints=tuple(wps),
        origin=(s.origin_lat, s.origin_lon, s.origin_alt),
        predicted=ev.to_predicted(),
        generator=dict(generator or {}),
        created=_now(),
        mapping_waypoints=[
            [[list(p) for p in pts] for pts in hour[: N + 1]] for hour in mapping.waypoints[:T]
        ],
        initial_battery_wh=e0,
    )


@lru_cache(maxsize=1)
def plan_schema() -> dict[str, Any]:
    """The shipped JSON Schema of the plan format."""
    return json.loads(resources.files(__package__).joinpath("plan.schema.json").read_text())


def _schema_problems(data: Any) -> list[str]:
    import jsonschema

    validator = jsonschema.Draft202012Validator(plan_schema())
    out = []
    for err in sorted(validator.iter_errors(data), key=lambda e: list(e.absolute_path)):
        where = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err.absolute_path)
        where = where.lstrip(".") or "plan"
        msg = err.message
        if err.validator == "enum" and where.startswith("schedule"):
            msg = f"action {err.instance!r} not in {{0, 1, 2}} (0 ground, 1 serve, 2 charge)"
        elif err.validator == "const" and where == "format":
            msg = f"unknown format {err.instance!r}; this uav-twin reads '{PLAN_FORMAT}'"
        out.append(f"{where}: {msg}"[:300])
    return out


def validate_plan_dict(data: Any) -> list[str]:
    """Every problem of a plan document (empty when valid)."""
    if not isinstance(data, dict):
        return ["expected a JSON object (a uav-twin plan)"]
    if "format" in data and data["format"] != PLAN_FORMAT:
        return [f"format: unknown format {data['format']!r}; this uav-twin reads '{PLAN_FORMAT}'"]
    problems = _schema_problems(data)
    if problems:
        return problems
    sched = data["schedule"]
    T, N = len(sched), len(sched[0])
    for t, row in enumerate(sched):
        if len(row) != N:
            problems.append(f"schedule[{t}]: has {len(row)} UAVs, schedule[0] has {N}")
    for key in ("total_users", "served_users", "waypoints"):
        if len(data[key]) != T:
            problems.append(f"{key}: has {len(data[key])} hours, schedule has {T}")
    if problems:
        return problems
    for key in ("total_users", "served_users"):
        flat = np.asarray(data[key] if key == "total_users" else [v for r in data[key] for v in r], float)
        if not np.all(np.isfinite(flat)):
            problems.append(f"{key}: every count must be a finite number (found NaN or infinity)")
    o = data["origin"]
    if not all(math.isfinite(float(o[k])) for k in ("lat", "lon", "alt")):
        problems.append("origin: lat, lon and alt must be finite numbers")
    for t in range(T):
        row = data["served_users"][t]
        if len(row) < N + 1:
            problems.append(f"served_users[{t}]: needs N+1 = {N + 1} entries (m = 0..N), got {len(row)}")
        m = sum(1 for a in sched[t] if a == SERVE)
        k = len(data["waypoints"][t])
        if k > m:
            problems.append(f"waypoints[{t}]: {k} waypoints but only {m} UAVs serve in hour {t}")
        elif k < m:
            problems.append(f"waypoints[{t}]: {m} UAVs serve in hour {t} but only {k} waypoints")
        if any(not math.isfinite(c) for p in data["waypoints"][t] for c in p):
            problems.append(f"waypoints[{t}]: coordinates must be finite metres")
    try:
        sc = Scenario.from_dict(data["scenario"], source="scenario")
        if sc.fleet.n_hours < T:
            problems.append(f"scenario.fleet.n_hours = {sc.fleet.n_hours} but the schedule has {T} hours")
    except ScenarioError as err:
        problems.append(str(err))
    else:
        problems += _start_problems(data.get("initial_battery_wh"), N, sc.battery.capacity_wh)
    return problems


def _start_problems(e0: Any, n_uavs: int, cap_wh: float) -> list[str]:
    if e0 is None:
        return []
    if len(e0) != n_uavs:
        return [f"initial_battery_wh: has {len(e0)} batteries, the schedule has {n_uavs} UAVs"]
    bad = [i for i, v in enumerate(e0) if not (math.isfinite(v) and 0.0 <= v <= cap_wh + 1e-9)]
    if bad:
        i = bad[0]
        return [f"initial_battery_wh[{i}]: expected 0 to {cap_wh:g} Wh (battery.capacity_wh), got {e0[i]}"]
    return []


def plan_from_dict(data: Any, source: str = "plan") -> Plan:
    problems = validate_plan_dict(data)
    if problems:
        raise PlanError(source, problems)
    o = data["origin"]
    return Plan(
        scenario=Scenario.from_dict(data["scenario"], source=f"{source}: scenario"),
        schedule=tuple(tuple(int(a) for a in r) for r in data["schedule"]),
        total_users=tuple(float(v) for v in data["total_users"]),
        served_users=tuple(tuple(float(v) for v in r) for r in data["served_users"]),
        waypoints=tuple(tuple((float(p[0]), float(p[1])) for p in h) for h in data["waypoints"]),
        origin=(float(o["lat"]), float(o["lon"]), float(o["alt"])),
        predicted=dict(data.get("predicted", {})),
        generator=dict(data.get("generator", {})),
        created=str(data.get("created", "")),
        mapping_waypoints=data.get("mapping_waypoints"),
        initial_battery_wh=(
            None
            if data.get("initial_battery_wh") is None
            else tuple(float(v) for v in data["initial_battery_wh"])
        ),
    )


def load_plan(path: str | Path) -> Plan:
    """Load and validate a plan file; raises PlanError with one line naming the problem."""
    p = Path(path)
    if not p.is_file():
        raise PlanError(str(p), ["plan file not found (make one with 'uav-twin plan --out FILE')"])
    try:
        data = json.loads(p.read_text(encoding="utf-8", errors="replace"))
    except json.JSONDecodeError as err:
        raise PlanError(str(p), [f"not valid JSON ({err})"]) from None
    return plan_from_dict(data, source=str(p))
