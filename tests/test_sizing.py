"""Fleet sizing (``uav-twin size``) on scenarios whose answer can be checked by hand."""

from __future__ import annotations

import json

import pytest

from uav_twin.cli import main
from uav_twin.policies.common.synthetic import synthetic_mapping
from uav_twin.policies.sizing import size_fleet
from uav_twin.twin.model import physics
from uav_twin.twin.model.scenario import load_scenario

NIGHT = (1, 1, 1, 1) + (0,) * 20  # one UAV must serve in each of hours 0-3, nobody else needs service


def test_night_service_needs_two_uavs_by_hand():
    s = load_scenario(None)
    # by hand: four hours of hover (4 x 227 W) exceed one 600 Wh battery; two UAVs serving two hours
    # each spend 2 x 227 Wh + a climb and a descent, and the day's charging refills them (1588 Wh of
    # net harvest a day at H_Chg), so two fly one day and every day.
    one_uav_wh = 4 * physics.hover_power(s)
    assert one_uav_wh > s.battery.capacity_wh > 2 * physics.hover_power(s) + physics.e_min(s, 1)
    res = size_fleet(s, synthetic_mapping(4, NIGHT))
    assert (res.one_day, res.perpetual) == (2, 2)
    below = [r for r in res.rows if r.n_uavs == 1]
    assert below and all(r.feasible is False for r in below)
    assert {tuple(r.infeasible_hours) for r in below} <= {
        (0, 1, 2, 3),
        (1, 2, 3),
        (0, 1, 2),
        (0, 1, 3),
        (0, 2, 3),
    }
    assert any(r.infeasible_hours for r in below)  # the proof names the hours


def test_default_scenario_sizes_and_json(capsys):
    rc = main(["size", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and set(out) == {"one_day", "perpetual", "rows"}
    n1, n2 = out["one_day"], out["perpetual"]
    assert 6 <= n1 <= n2 <= 64  # one day never needs more than every day
    rows = {(r["n_uavs"], r["periodic"]): r for r in out["rows"]}
    assert rows[(n1, False)]["feasible"] and rows[(n1 - 1, False)]["feasible"] is False
    assert rows[(n2, True)]["feasible"] and rows[(n2 - 1, True)]["feasible"] is False
    assert rows[(n1, False)]["objective"] is not None


@pytest.mark.parametrize(
    "argv, words",
    [
        (["size", "--months", "0-3"], "--months: expected A-B with 1 <= A <= B <= 12"),
        (["size", "--months", "may"], "--months: expected A-B with months 1..12"),
        (["size", "--max-uavs", "0"], "--max-uavs: expected a fleet size >= 1"),
    ],
)
def test_size_bad_input_is_one_line(argv, words, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "\n" not in err


def test_months_table_and_figure_on_clear_sky_sun(tmp_path, capsys):
    fig = tmp_path / "months.png"
    assert main(["size", "--months", "6-6", "--json", "--figure", str(fig)]) == 0
    out = json.loads(capsys.readouterr().out)
    (june,) = out["months"]
    # the paper's 1 m^2 panel on clear-sky sun: June's peak harvest (about 260 W) barely beats hover
    # (227 W), too little to carry the night's service: no fleet runs forever
    assert june["date"].endswith("-06-15") and june["perpetual"] is None and june["harvest_wh_per_uav"] > 1500
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
