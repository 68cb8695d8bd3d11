"""``uav-twin sweep``: a 4-cell grid end to end on embedded Ray (the table read back from Parquet and
CSV, the figures written), a repeated command skipping the finished cells, a cell with a bad scenario
value failing alone with its message, and bad input (unknown field, empty grid, unreachable
``--address``) as one line with exit 2."""

from __future__ import annotations

import socket
import subprocess
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest
import tomli_w

from support import uav_twin_argv
from uav_twin.tools.sweep.cells import run_cell
from uav_twin.tools.sweep.engine import check_address, done_rows
from uav_twin.tools.sweep.spec import load_sweep
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import load_scenario

SMALL = """
[sweep]
run = "plan"
scenario = "eight-hours.toml"

[grid]
"fleet.n_uavs" = [17, 0]
planner = ["greedy", "exact"]
"""


def _eight_hours(d: Path) -> None:
    """The paper's day cut to its first 8 hours (the exact planner takes a fraction of a second)."""
    base = load_scenario(None)
    s = base.override(**{"fleet.n_hours": 8, "users.per_hour": tuple(base.users.per_hour[:8])})
    (d / "eight-hours.toml").write_text(tomli_w.dumps(s.to_dict()))


def _sweep(*args: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run(uav_twin_argv("sweep", *args), capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def swept(tmp_path_factory) -> tuple[Path, Path, subprocess.CompletedProcess]:
    d = tmp_path_factory.mktemp("sweep")
    f = d / "small.toml"
    f.write_text(SMALL)
    _eight_hours(d)
    return f, d / "out", _sweep(str(f), "--out", str(d / "out"), "--workers", "2")


def test_a_grid_runs_on_embedded_ray_into_one_table(swept) -> None:
    f, out, proc = swept
    assert proc.returncode == 1, proc.stderr  # two cells failed: reported, the others ran
    table = pq.read_table(out / "results.parquet").to_pandas()
    csv = pd.read_csv(out / "results.csv")
    assert list(table["cell"]) == list(csv["cell"]) == [c.id for c in load_sweep(f).cells()]
    assert list(zip(table["fleet.n_uavs"], table["planner"], strict=True)) == [
        (17, "greedy"),
        (17, "exact"),
        (0, "greedy"),
        (0, "exact"),
    ]
    ok = table[table["status"] == "ok"]
    assert len(ok) == 2 and (ok["violations"] == 0).all() and ok["feasible"].all()
    # the exact planner beats greedy within its bound: the cells really planned the day
    by = ok.set_index("planner")
    assert by.loc["exact", "objective"] > by.loc["greedy", "objective"] > 0
    assert by.loc["exact", "objective"] <= by.loc["exact", "bound"] + 1e-6
    assert (table["wall_s"] > 0).all() and table["node"].notna().all()
    assert "4 cells, 4 run now" in proc.stdout and "2 failed" in proc.stdout


def test_a_bad_scenario_value_fails_its_cell_alone(swept) -> None:
    _f, out, _proc = swept
    table = pd.read_csv(out / "results.csv")
    bad = table[table["fleet.n_uavs"] == 0]
    assert list(bad["status"]) == ["failed", "failed"]
    for msg in bad["error"]:
        assert "fleet.n_uavs" in msg and "\n" not in msg


def test_repeating_the_command_skips_finished_cells_and_figures_are_drawn(swept) -> None:
    f, out, _proc = swept
    before = (out / "rows.jsonl").read_text()
    again = _sweep(str(f), "--out", str(out))
    assert "0 run now" in again.stdout and "4 done before" in again.stdout, again.stdout + again.stderr
    assert (out / "rows.jsonl").read_text() == before
    plot = _sweep("--plot", str(out))
    assert plot.returncode == 0, plot.stderr
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert "objective_vs_fleet_n_uavs.png" in figs
    assert all((out / "figures" / n).stat().st_size > 5000 for n in figs)


def test_a_cell_runs_outside_ray_with_the_same_row(tmp_path: Path) -> None:
    spec = load_sweep(_write(tmp_path, SMALL))
    c = spec.cells()[0]
    task = {"kind": "plan", "base": spec.base, "mapping": "default", "options": spec.options}
    row = run_cell({**task, "sites": {}, "params": c.params, "id": c.id, "out": str(tmp_path)})
    assert row["status"] == "ok" and row["cell"] == c.id and row["objective"] > 0
    assert done_rows(tmp_path) == {}  # rows are the engine's to keep


def _write(d: Path, text: str) -> Path:
    _eight_hours(d)
    f = d / "s.toml"
    f.write_text(text)
    return f


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (
            '[sweep]\nrun = "plan"\n[grid]\n"fleet.n_uav" = [3]\n',
            "fleet.n_uav: unknown field (did you mean 'fleet.n_uavs'?)",
        ),
        ('[sweep]\nrun = "plan"\n[grid]\n', "[grid] is empty"),
        ('[sweep]\nrun = "plan"\n[grid]\nplanner = []\n', "planner: empty list"),
        ('[sweep]\nrun = "fly"\n[grid]\nplanner = ["exact"]\n', "run = 'fly'"),
        ('[sweep]\n[grid]\nplanner = ["exact"]\n[options]\nepisodes = 3\n', "episodes: not an option"),
        ('[grid]\nsite = ["nowhere"]\n', "site 'nowhere': not in [sites]"),
        ("[grid\n", "not a TOML file"),
    ],
)
def test_bad_sweep_files_are_one_line(tmp_path: Path, text: str, needle: str) -> None:
    with pytest.raises(UavTwinError) as err:
        load_sweep(_write(tmp_path, text))
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_bad_input_on_the_command_line_exits_2(tmp_path: Path) -> None:
    f = _write(tmp_path, '[sweep]\nrun = "plan"\n[grid]\n"fleet.n_uav" = [3]\n')
    proc = _sweep(str(f), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "unknown field" in proc.stderr
    assert not (tmp_path / "o").exists()
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    good = _write(tmp_path, SMALL)
    proc = _sweep(str(good), "--out", str(tmp_path / "o"), "--address", f"127.0.0.1:{port}")
    assert proc.returncode == 2 and "no Ray cluster answers there" in proc.stderr, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    with pytest.raises(UavTwinError, match="expected auto or HOST:PORT"):
        check_address("somewhere")
    assert _sweep("--plot", str(tmp_path / "nothing")).returncode == 2
