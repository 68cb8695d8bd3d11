"""Run a sweep's cells as Ray tasks and keep their rows: one JSON line per finished cell in
``DIR/rows.jsonl`` (appended and flushed as each cell ends, so a crash or Ctrl-C loses nothing that
finished), and the tidy table ``DIR/results.parquet`` / ``DIR/results.csv`` (one row per cell of the
grid that has run), rewritten at the end and on interruption.

Without an address Ray starts embedded on this machine with ``workers`` CPUs; with one (``auto`` or
HOST:PORT of a cluster's head) the sweep joins that cluster and ``workers`` caps the cells in flight.
Cells already in ``rows.jsonl`` with their id are not run again (``retry_failed``: failed ones are).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uav_twin.tools.sweep.spec import SweepSpec
from uav_twin.twin.model.errors import UavTwinError

ROWS = "rows.jsonl"
TABLE = "results"


@dataclass(frozen=True)
class SweepResult:
    """How a sweep went: cells of the grid, run now, skipped (done before), failed (in the table)."""

    cells: int
    ran: int
    skipped: int
    failed: int
    wall_s: float
    table: Path
    interrupted: bool = False


def done_rows(out: Path) -> dict[str, dict[str, Any]]:
    """The rows already in ``out/rows.jsonl`` by cell id (the last one of an id wins; a line cut by
    a crash is ignored)."""
    rows: dict[str, dict[str, Any]] = {}
    f = out / ROWS
    if not f.is_file():
        return rows
    for line in f.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict) and "cell" in row:
            rows[row["cell"]] = row
    return rows


def write_table(spec: SweepSpec, out: Path, rows: dict[str, dict[str, Any]]) -> Path:
    """``results.parquet`` and ``results.csv`` from ``rows`` (:func:`done_rows`) of this grid's cells,
    in grid order."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    ordered = [rows[c.id] for c in spec.cells() if c.id in rows]
    df = pd.DataFrame(ordered)
    if spec.kind == "train" and len(df):
        best = {r["cell"] for r in best_models(spec, rows)}
        df["best_of_case"] = df["cell"].isin(best)
    first = ["cell", *spec.grid, "status", "error", "wall_s", "node"]
    df = df[[c for c in first if c in df] + [c for c in df if c not in first]]
    for c in df.columns:  # mixed columns (None beside numbers, lists) stay readable by both formats
        if df[c].map(lambda v: isinstance(v, (list, dict))).any():
            df[c] = df[c].map(json.dumps)
    tmp = out / f".{TABLE}.parquet.tmp"
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), tmp)
    os.replace(tmp, out / f"{TABLE}.parquet")
    df.to_csv(out / f".{TABLE}.csv.tmp", index=False)
    os.replace(out / f".{TABLE}.csv.tmp", out / f"{TABLE}.csv")
    return out / f"{TABLE}.csv"


def check_address(address: str | None) -> None:
    """One line, before Ray is started, when HOST:PORT does not answer (``auto`` is Ray's to find)."""
    if address in (None, "auto"):
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise UavTwinError(f"--address {address!r}: expected auto or HOST:PORT (the Ray head's GCS port)")
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=3.0).close()
    except OSError as err:
        raise UavTwinError(
            f"--address {address}: no Ray cluster answers there ({err.strerror or err}); start one with "
            f"'ray start --head --port {port}' or drop --address to run embedded"
        ) from None


def _start_ray(address: str | None, cpus: int) -> None:
    """Ray embedded with ``cpus`` CPUs, or joined to the cluster at ``address``."""
    import ray

    env = {"env_vars": {"OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}}
    kw: dict[str, Any] = {"runtime_env": env, "logging_level": logging.ERROR, "log_to_driver": False}
    if address is None:
        kw.update(num_cpus=cpus, include_dashboard=False)
    try:  # "local": a new embedded instance, never a cluster someone started with `ray start`
        ray.init(address=address or "local", **kw)
    except (ConnectionError, RuntimeError, ValueError) as err:
        raise UavTwinError(f"--address {address}: Ray could not join ({str(err).splitlines()[0]})") from None


def run_sweep(
    spec: SweepSpec,
    out: Path,
    *,
    address: str | None = None,
    workers: int | None = None,
    retry_failed: bool = False,
    progress: Callable[[dict[str, Any] | None, int, int], None] | None = None,
) -> SweepResult:
    """Run the cells of ``spec`` not done yet in ``out``; see the module docstring.  ``progress(row,
    done, todo)`` is called once with ``row = None`` before the first cell, then after each."""
    check_address(address)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(spec.path, out / "sweep.toml")
    cells = spec.cells()
    done = done_rows(out)
    keep = {k for k, r in done.items() if r.get("status") == "ok" or not retry_failed}
    todo = [c for c in cells if c.id not in keep]
    t0 = time.perf_counter()
    if not todo:
        return _result(spec, out, ran=0, skipped=len(cells), wall_s=0.0)
    import ray

    from uav_twin.tools.sweep.cells import run_cell

    if address is None:
        workers = workers or max(1, int((os.cpu_count() or 1) // spec.cpus))
        _start_ray(None, max(1, int(workers * spec.cpus)))
    else:
        _start_ray(address, 0)
        workers = workers or max(1, int(ray.cluster_resources().get("CPU", 1) // spec.cpus))
    remote = ray.remote(run_cell).options(num_cpus=spec.cpus, max_retries=0)
    base = {"kind": spec.kind, "base": spec.base, "mapping": spec.mapping, "options": spec.options}
    base.update(sites=spec.sites, out=str(out.resolve()))
    queue, pending, ran, interrupted = list(todo), {}, 0, False
    if progress is not None:
        progress(None, 0, len(todo))
    try:
        with open(out / ROWS, "a") as rows:
            while queue or pending:
                while queue and len(pending) < workers:
                    c = queue.pop(0)
                    pending[remote.remote({**base, "params": c.params, "id": c.id})] = c
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    row = _row(ray, ref, pending.pop(ref))
                    rows.write(json.dumps(row, default=str) + "\n")
                    rows.flush()
                    ran += 1
                    if progress is not None:
                        progress(row, ran, len(todo))
    except KeyboardInterrupt:
        interrupted = True
        for ref in pending:
            ray.cancel(ref, force=True)
    finally:
        ray.shutdown()
    wall = time.perf_counter() - t0
    return _result(spec, out, ran=ran, skipped=len(cells) - len(todo), wall_s=wall, interrupted=interrupted)


def _row(ray: Any, ref: Any, cell: Any) -> dict[str, Any]:
    """The cell's row; a task that died (worker crash, out of memory) becomes a failed row."""
    try:
        return ray.get(ref)
    except Exception as err:
        line = str(err).strip().splitlines()
        return {
            "cell": cell.id,
            **cell.params,
            "status": "failed",
            "error": f"{type(err).__name__}: {line[0] if line else ''}",
        }


def _result(spec: SweepSpec, out: Path, *, ran: int, skipped: int, wall_s: float, interrupted: bool = False):
    """The table written from ``rows.jsonl`` (read once), and the sweep's counts."""
    rows = done_rows(out)
    cells = spec.cells()
    failed = sum(1 for c in cells if rows.get(c.id, {}).get("status") == "failed")
    table = write_table(spec, out, rows)
    return SweepResult(len(cells), ran, skipped, failed, wall_s, table, interrupted)


def best_models(spec: SweepSpec, rows: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """For a train sweep: per case (the grid values but the seed), the row of the seed whose plan
    scored best (``rows``: :func:`done_rows`)."""
    cases: dict[str, dict[str, Any]] = {}
    for c in spec.cells():
        r = rows.get(c.id)
        if not r or r.get("status") != "ok" or r.get("objective") is None:
            continue
        case = json.dumps({k: v for k, v in c.params.items() if k != "seed"}, sort_keys=True)
        if case not in cases or r["objective"] > cases[case]["objective"]:
            cases[case] = r
    return list(cases.values())
