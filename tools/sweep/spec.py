"""A sweep file (TOML): a base scenario, a grid of values and what each cell of the grid runs.

::

    [sweep]
    run = "plan"              # plan | size | train | run (see docs/sweep.md)
    scenario = ""             # base scenario file, relative to the sweep file ("": the paper's)
    mapping = "default"       # "default" (shipped P2 mapping), "p2" (each cell computes its own), or a file

    [grid]                    # every combination is one cell
    "fleet.n_uavs" = [17, 18] # any scenario field, dotted
    planner = ["greedy", "exact"]

    [options]                 # settings of every cell (names per kind: docs/sweep.md)
    time_limit = 60

    [sites.oxford]            # named sites for a grid key `site` (fields of the scenario's [site])
    origin_lat = 39.507

Grid keys besides scenario fields: ``planner``, ``seed`` (the learner's), ``month`` (1-12: the 15th of
that month in the base date's year), ``date`` (YYYY-MM-DD), ``site`` (a name from ``[sites]``),
``uavs`` (= ``fleet.n_uavs``), ``periodic`` (true/false).  A key that is neither is bad input (one
line); a value that a cell cannot use fails that cell alone.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import Scenario, load_scenario

#: what a cell runs, and the CPUs it declares to Ray (a flown day: the executor and the twin process)
KINDS: dict[str, float] = {"plan": 1.0, "size": 1.0, "train": 1.0, "run": 2.0}
SPECIAL_KEYS = ("planner", "seed", "month", "date", "site", "uavs", "periodic")
#: the options a cell kind reads from [options], with their defaults
OPTIONS: dict[str, dict[str, Any]] = {
    "plan": {"time_limit": 120.0, "bin_wh": 2.0, "periodic": False},
    "size": {"max_uavs": 40},
    "train": {"episodes": 400, "preset": "model-pi", "eval_every": 100, "time_limit": 120.0, "bin_wh": 2.0},
    "run": {"hours": "", "time_limit": 120.0, "bin_wh": 2.0, "periodic": False},
}
_SECTIONS = {"sweep", "grid", "options", "sites"}


@dataclass(frozen=True)
class Cell:
    """One point of the grid: its parameters (grid key -> value) and a stable id (its hash)."""

    params: dict[str, Any]
    id: str


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file.  ``base`` is the base scenario as a dict (sent to the cells as is)."""

    path: Path
    kind: str
    base: dict[str, Any]
    mapping: str
    grid: dict[str, list[Any]]
    options: dict[str, Any]
    sites: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def cpus(self) -> float:
        """CPUs one cell declares."""
        return KINDS[self.kind]

    def cells(self) -> list[Cell]:
        """Every combination of the grid, in file order (the last key varies fastest)."""
        keys = list(self.grid)
        out = []
        for values in itertools.product(*(self.grid[k] for k in keys)):
            params = dict(zip(keys, values, strict=True))
            out.append(Cell(params, self.cell_id(params)))
        return out

    def cell_id(self, params: dict[str, Any]) -> str:
        """A hash of everything that decides a cell's result: kind, base, mapping, options, params."""
        blob = json.dumps(
            [self.kind, self.base, self.mapping, self.options, self.sites, params],
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(blob.encode()).hexdigest()[:12]


def load_sweep(path: str | Path) -> SweepSpec:
    """Parse and check a sweep file; bad input raises one line naming the problem and the fix."""
    p = Path(path)
    if not p.is_file():
        raise UavTwinError(f"{p}: no such sweep file (see examples/sweep-small.toml)")
    try:
        data = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise UavTwinError(f"{p}: not a TOML file ({err})") from None
    unknown = set(data) - _SECTIONS
    if unknown:
        raise UavTwinError(
            f"{p}: unknown section [{sorted(unknown)[0]}] (sections: {', '.join(sorted(_SECTIONS))})"
        )
    head = _table(p, data, "sweep")
    kind = head.get("run", "plan")
    if kind not in KINDS:
        raise UavTwinError(f"{p}: [sweep] run = {kind!r}: expected one of {', '.join(KINDS)}")
    extra = set(head) - {"run", "scenario", "mapping"}
    if extra:
        raise UavTwinError(f"{p}: [sweep] {sorted(extra)[0]}: unknown key (keys: run, scenario, mapping)")
    base = _base_scenario(p, head.get("scenario", ""))
    mapping = _mapping_source(p, head.get("mapping", "default"))
    sites = _table(p, data, "sites")
    grid = _grid(p, _table(p, data, "grid"), base, sites)
    options = _options(p, kind, _table(p, data, "options"))
    return SweepSpec(p, kind, base.to_dict(), mapping, grid, options, sites)


def _table(p: Path, data: dict, name: str) -> dict:
    t = data.get(name, {})
    if not isinstance(t, dict):
        raise UavTwinError(f"{p}: [{name}] must be a table")
    return t


def _base_scenario(p: Path, ref: str) -> Scenario:
    if not ref:
        return load_scenario(None)
    f = (p.parent / ref).resolve()
    if not f.is_file():
        raise UavTwinError(f"{p}: [sweep] scenario = {ref!r}: no such file (relative to the sweep file)")
    return load_scenario(f)


def _mapping_source(p: Path, ref: str) -> str:
    if ref in ("default", "p2"):
        return ref
    f = (p.parent / ref).resolve()
    if not f.is_file():
        raise UavTwinError(f"{p}: [sweep] mapping = {ref!r}: expected 'default', 'p2' or a mapping file")
    return str(f)


def _grid(p: Path, grid: dict, base: Scenario, sites: dict) -> dict[str, list[Any]]:
    if not grid:
        raise UavTwinError(f"{p}: [grid] is empty: give at least one key with a list of values")
    fields = {f"{sec}.{k}" for sec, body in base.to_dict().items() for k in body}
    out: dict[str, list[Any]] = {}
    for key, values in grid.items():
        if key not in fields and key not in SPECIAL_KEYS:
            hint = f" (did you mean '{_near(key, fields)}'?)" if _near(key, fields) else ""
            raise UavTwinError(
                f"{p}: [grid] {key}: unknown field{hint}; use a dotted scenario field (uav-twin scenario "
                f"show lists them) or one of {', '.join(SPECIAL_KEYS)}"
            )
        vals = values if isinstance(values, list) else [values]
        if not vals:
            raise UavTwinError(f"{p}: [grid] {key}: empty list of values")
        if key == "site":
            missing = [v for v in vals if v not in sites]
            if missing:
                raise UavTwinError(
                    f"{p}: [grid] site {missing[0]!r}: not in [sites] (add [sites.{missing[0]}])"
                )
        out[key] = vals
    return out


def _near(key: str, fields: set[str]) -> str | None:
    """The scenario field closest to a misspelt ``key``, if one is close."""
    import difflib

    close = difflib.get_close_matches(key, sorted(fields), n=1, cutoff=0.8)
    return close[0] if close else None


def _options(p: Path, kind: str, given: dict) -> dict[str, Any]:
    known = OPTIONS[kind]
    for k in given:
        if k not in known:
            raise UavTwinError(f"{p}: [options] {k}: not an option of run = {kind!r} ({', '.join(known)})")
    return {**known, **given}
