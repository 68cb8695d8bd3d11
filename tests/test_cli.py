"""The front door: help, version, and one-line exit-2 errors for bad input."""

from __future__ import annotations

import subprocess
import sys

import pytest

from support import PAPER_MIN_SERVING, synthetic_mapping
from uav_twin.missions.plan import make_plan
from uav_twin.twin.model.scenario import Scenario, load_scenario


def cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "uav_twin", *args], capture_output=True, text=True, timeout=timeout
    )


def test_help_and_version():
    r = cli("--help")
    assert r.returncode == 0
    for verb in ("run", "plan", "train", "replay", "twin", "p2", "evaluate", "scenario"):
        assert verb in r.stdout
    r = cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("uav-twin ")


def test_scenario_init_show_check(tmp_path):
    out = tmp_path / "s.toml"
    assert cli("scenario", "init", "--out", str(out)).returncode == 0
    assert load_scenario(out) == Scenario()
    r = cli("scenario", "show", "--scenario", str(out))
    assert r.returncode == 0 and "airframe.v_up" in r.stdout and "m/s" in r.stdout
    assert cli("scenario", "check", "--scenario", str(out)).returncode == 0


def _assert_one_line_error(r: subprocess.CompletedProcess, needle: str) -> None:
    assert r.returncode == 2, (r.stdout, r.stderr)
    err = r.stderr.strip()
    assert needle in err, err
    assert len(err.splitlines()) == 1 and "Traceback" not in r.stderr


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        (None, "scenario file not found"),
        ("[airframe]\nv_dn = 0\n", "airframe.v_dn: must be > 0.0"),
        ("[fleet]\nn_uavs = true\n", "fleet.n_uavs: expected an integer"),
    ],
)
def test_bad_scenario_exits_2_with_one_line(tmp_path, content, needle):
    path = tmp_path / "s.toml"
    if content is not None:
        path.write_text(content)
    _assert_one_line_error(cli("scenario", "check", "--scenario", str(path)), needle)


def test_evaluate_good_and_bad_plan(tmp_path):
    plan = make_plan(Scenario(), synthetic_mapping(PAPER_MIN_SERVING, 17), [[0] * 17] * 24, {})
    path = tmp_path / "plan.json"
    plan.save(path)
    r = cli("evaluate", str(path))
    # Nobody serves: the service floor breaks, reported as a result, exit 1 (not bad input).
    assert r.returncode == 1 and "INFEASIBLE" in r.stdout
    path.write_text('{"format": "uav-twin.plan/1"}')
    _assert_one_line_error(cli("evaluate", str(path)), "is a required property")
    _assert_one_line_error(cli("evaluate", str(tmp_path / "missing.json")), "plan file not found")


def test_unknown_flag_is_usage_error():
    r = cli("scenario", "show", "--bogus")
    assert r.returncode == 2 and "unrecognized arguments" in r.stderr
