"""P2: clear one-line errors for bad P2 parameters and bad `uav-twin p2` flags; the CLI end to end."""

from __future__ import annotations

import json

import pytest

from uav_twin.cli import main
from uav_twin.policies.p2.mapping import compute_mapping
from uav_twin.twin.model.errors import ScenarioError, UavTwinError
from uav_twin.twin.model.mapping import load_mapping
from uav_twin.twin.model.scenario import Scenario

S = Scenario()


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("radio.coverage_radius_m", 0.0, "radio.coverage_radius_m"),
        ("radio.area_m", -5.0, "radio.area_m"),
        ("radio.rbs_per_uav", 0, "radio.rbs_per_uav"),
        ("radio.min_rate_bps", 0.0, "radio.min_rate_bps"),
        ("radio.f_c_hz", 10.0, "radio.f_c_hz"),
        ("users.hotspot_share", 1.5, "users.hotspot_share"),
        ("users.hotspot_sigma_m", 0.0, "users.hotspot_sigma_m"),
        ("users.users_per_hotspot", 0, "users.users_per_hotspot"),
        ("users.per_hour", (10,) * 23, "users.per_hour"),
        ("users.per_hour", (-1,) + (0,) * 23, "users.per_hour"),
    ],
)
def test_bad_p2_parameters_name_the_field(field, value, needle):
    with pytest.raises(ScenarioError) as err:
        S.override(**{field: value})
    msg = str(err.value)
    assert needle in msg and "\n" not in msg


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"users.hotspot_margin_m": 1000.0}, "users.hotspot_margin_m"),
        ({"radio.min_rate_bps": 1e9}, "radio.rbs_per_uav"),
        ({"radio.tx_psd_dbm_hz": -190.0}, "radio.rbs_per_uav"),
    ],
)
def test_clashing_p2_parameters_fail_before_computing(changes, needle):
    with pytest.raises(UavTwinError) as err:
        compute_mapping(S.override(**changes), n_uavs=2)
    assert needle in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "argv",
    [
        ["p2", "--method", "bogus", "--out", "x.json"],
        ["p2", "--uavs", "0", "--out", "x.json"],
        ["p2", "--hours", "30", "--out", "x.json"],
        ["p2", "--hours", "a-b", "--out", "x.json"],
        ["p2", "--scenario", "missing.toml", "--out", "x.json"],
    ],
)
def test_cli_bad_flags_exit_2_with_one_line(argv, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own errors (bad --method choice)
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err and len(err.splitlines()) == 1
    assert not (tmp_path / "x.json").exists()


def test_cli_p2_writes_mapping_and_figures(tmp_path, capsys):
    sc = tmp_path / "s.json"
    per_hour = [0] * 24
    per_hour[5], per_hour[6] = 40, 120
    sc.write_text(json.dumps({"users": {"per_hour": per_hour}}))
    out = tmp_path / "m.json"
    rc = main(["p2", "--scenario", str(sc), "--uavs", "4", "--out", str(out), "--figures", str(tmp_path)])
    assert rc == 0
    mp = load_mapping(out)
    assert mp.max_uavs == 4 and mp.total_users[6] == 120
    assert mp.served_users[6][-1] >= 0.85 * 120
    assert (tmp_path / "p2_curves.png").stat().st_size > 1000
    assert (tmp_path / "p2_hour06.png").stat().st_size > 1000
    assert "wrote" in capsys.readouterr().out
