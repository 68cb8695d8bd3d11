"""Scenario: Table I defaults, TOML/JSON round trips, one-line errors naming the field."""

from __future__ import annotations

import json

import pytest

from uav_twin.twin.model.errors import ScenarioError
from uav_twin.twin.model.scenario import Scenario, field_docs, load_scenario, save_scenario


def test_defaults_are_table_one():
    s = Scenario()
    assert s.heights == (0.0, 300.0, 1400.0)
    assert (s.solar.i_max, s.solar.k_c, s.solar.eta_c, s.solar.panel_area) == (2000.0, 150.0, 0.25, 1.0)
    assert (s.airframe.v_lv, s.airframe.v_up, s.airframe.v_dn) == (6.0, 4.0, 4.0)
    assert s.airframe.rotor_radius == 0.3 and s.airframe.weight_n == pytest.approx(49.0)
    assert s.airframe.rho == 1.225 and s.battery.capacity_wh == 600.0 and s.airframe.p_static == 5.0
    assert (s.airframe.c_d0, s.airframe.sigma, s.airframe.v_tip) == (5e-4, 0.056, 150.0)
    assert s.service.p_min == 0.85 and s.fleet.n_hours == 24 and s.fleet.n_uavs == 17
    assert s.battery.initial_wh == s.battery.capacity_wh
    assert s.service.c_energy == 0.1


def test_frozen():
    s = Scenario()
    with pytest.raises(AttributeError):
        s.fleet.n_uavs = 3  # type: ignore[misc]


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_round_trip(tmp_path, suffix):
    s = Scenario().override(**{"fleet.n_uavs": 15, "airframe.profile_drag": False})
    path = tmp_path / f"s{suffix}"
    save_scenario(s, path)
    assert load_scenario(path) == s


def test_partial_file_over_defaults(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("[fleet]\nn_uavs = 5\n[levels]\nserve = 250\n")
    s = load_scenario(p)
    assert s.fleet.n_uavs == 5 and s.levels.serve == 250.0 and s.levels.charge == 1400.0


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[airframe]\nv_up = -4\n", "airframe.v_up: must be > 0.0"),
        ("[service]\np_min = 1.5\n", "service.p_min: must be <= 1.0"),
        ("[service]\np_min = 0\n", "service.p_min: must be > 0.0"),
        ("[fleet]\nbogus = 1\n", "unknown field 'fleet.bogus'"),
        ("[nope]\nx = 1\n", "unknown section 'nope'"),
        ('[fleet]\nn_uavs = "many"\n', "fleet.n_uavs: expected an integer"),
        ("[fleet]\nn_uavs = 2.5\n", "fleet.n_uavs: expected an integer"),
        ('[airframe]\nprofile_drag = "yes"\n', "airframe.profile_drag: expected true or false"),
        ("[levels]\nserve = 2000\n", "ground < serve < charge"),
        ("[battery]\ninitial_wh = 700\n", "battery.initial_wh: must be <= battery.capacity_wh"),
        ('[site]\ndate = "June"\n', "site.date: expected YYYY-MM-DD"),
        ("[fleet\n", "not valid TOML"),
    ],
)
def test_bad_values_give_one_line_naming_the_field(tmp_path, text, needle):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(p)
    msg = str(err.value)
    assert needle in msg and "\n" not in msg and str(p) in msg


def test_missing_file_and_bad_json(tmp_path):
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario(tmp_path / "missing.toml")
    p = tmp_path / "s.json"
    p.write_text(json.dumps([1, 2]))
    with pytest.raises(ScenarioError, match="expected a table of sections"):
        load_scenario(p)


def test_every_field_is_documented_with_a_unit_column():
    rows = field_docs()
    assert len(rows) > 40
    assert all(doc for _, _, _, doc in rows)


def test_scenario_docs_list_every_field():
    from pathlib import Path

    text = (Path(__file__).parent.parent / "docs" / "scenario.md").read_text()
    missing = [name for name, *_ in field_docs() if f"`{name}`" not in text]
    assert not missing, f"docs/scenario.md lacks {missing}"
