"""Plan format, validation, atomic writing and the one evaluator."""

from __future__ import annotations

import json

import numpy as np
import pytest

from support import PAPER_MIN_SERVING, synthetic_mapping
from uav_twin.missions.plan import PLAN_FORMAT, load_plan, make_plan, plan_from_dict, plan_schema
from uav_twin.twin.model.errors import PlanError
from uav_twin.twin.model.evaluate import evaluate, min_serving
from uav_twin.twin.model.mapping import ServiceMap, load_mapping
from uav_twin.twin.model.physics import e_min, transition_table
from uav_twin.twin.model.scenario import Scenario

S = Scenario()
MAP = synthetic_mapping(PAPER_MIN_SERVING, 17)


def _feasible_schedule(n: int = 17) -> np.ndarray:
    """A simple greedy: the fullest UAVs serve the hourly minimum; the rest charge where it pays."""
    from uav_twin.twin.model.physics import charging_pays

    need = min_serving(MAP.served_users, MAP.total_users, 0.85)
    pays = charging_pays(S)
    tab = transition_table(S)
    sched = np.zeros((24, n), dtype=int)
    e = np.full(n, 600.0)
    prev = np.zeros(n, dtype=int)
    for t, k in enumerate(need):
        order = np.argsort(-e, kind="stable")
        row = np.where(pays[t], 2, 0) * np.ones(n, dtype=int)
        row[order[:k]] = 1
        sched[t] = row
        e, *_ = tab.step(t, prev, row, e)
        prev = row
    return sched


def test_evaluator_battery_and_objective_by_hand():
    sched = np.zeros((3, 2), dtype=int)
    sched[:, 0] = [1, 1, 0]  # UAV 0: climb to serve, hold, land
    sched[:, 1] = [0, 2, 2]  # UAV 1: ground, climb to charge, hold
    served = [[0, 18, 20]] * 3
    ev = evaluate(S, sched, served, [20, 20, 20])
    tab = transition_table(S)
    e0 = 600.0 - tab.used_wh[0, 0, 1]
    assert ev.battery_end_wh[0, 0] == pytest.approx(e0)
    assert ev.battery_end_wh[1, 0] == pytest.approx(e0 - tab.used_wh[1, 1, 1])
    assert ev.battery_end_wh[2, 0] == pytest.approx(e0 - tab.used_wh[1, 1, 1] - tab.used_wh[2, 1, 0])
    assert ev.battery_end_wh[0, 1] == 600.0
    assert list(ev.n_serving) == [1, 1, 0]
    assert list(ev.served_users) == [18, 18, 0]
    expect = 36 + 0.1 * (ev.harvest_wh.sum() - ev.consumption_wh.sum())
    assert ev.objective == pytest.approx(expect)
    # Hour 2 nobody serves while 20 users wait: C3.2 breaks there (and only there).
    assert ev.c32_violations == [2]


def test_evaluator_flags_sustainability():
    # One UAV serving all night runs below E_min: C3.1 and then an empty battery.
    sched = np.ones((5, 1), dtype=int)
    ev = evaluate(S, sched, [[0, 0]] * 5, [0] * 5)
    assert ev.c31_violations and not ev.feasible
    first = ev.c31_violations[0][0]
    assert ev.battery_end_wh[first, 0] < float(e_min(S, 1))
    assert ev.battery_end_wh[first - 1, 0] >= float(e_min(S, 1))
    assert ev.empty_battery


def test_make_plan_roundtrip_and_prediction(tmp_path):
    sched = _feasible_schedule()
    plan = make_plan(S, MAP, sched, {"policy": "test"})
    assert plan.predicted["feasible"], plan.predicted
    path = tmp_path / "plan.json"
    plan.save(path)
    again = load_plan(path)
    assert again.schedule == plan.schedule and again.waypoints == plan.waypoints
    assert again.evaluate().objective == pytest.approx(plan.predicted["objective"], abs=1e-3)
    assert np.asarray(again.predicted["battery_wh"]).shape == (24, 17)
    # k-th serving UAV takes the k-th waypoint of its hour.
    t = 9
    serving = [i for i in range(17) if sched[t, i] == 1]
    assert again.serving_position(t, serving[1]) == again.waypoints[t][1]
    assert again.serving_position(t, next(i for i in range(17) if sched[t, i] != 1)) is None
    import jsonschema

    jsonschema.validate(json.loads(path.read_text()), plan_schema())


def _plan_dict() -> dict:
    return make_plan(S, MAP, _feasible_schedule(), {"policy": "test"}).to_dict()


@pytest.mark.parametrize(
    ("mutate", "needle"),
    [
        (lambda d: d.__setitem__("format", "uav-twin.plan/9"), "unknown format"),
        (lambda d: d["schedule"][3].__setitem__(2, 5), "schedule[3][2]: action 5 not in {0, 1, 2}"),
        (lambda d: d["schedule"][4].pop(), "schedule[4]: has 16 UAVs"),
        (lambda d: d["waypoints"][9].append([1.0, 2.0]), "waypoints[9]: 7 waypoints but only 6 UAVs serve"),
        (lambda d: d["waypoints"][9].pop(), "waypoints[9]: 6 UAVs serve in hour 9 but only 5"),
        (lambda d: d["total_users"].pop(), "total_users: has 23 hours"),
        (lambda d: d["served_users"][2].pop(), "served_users[2]: needs N+1 = 18 entries"),
        (lambda d: d.pop("origin"), "'origin' is a required property"),
        (lambda d: d["scenario"]["airframe"].__setitem__("v_up", -1), "airframe.v_up: must be > 0.0"),
        (lambda d: d.__setitem__("extra", 1), "Additional properties"),
    ],
)
def test_plan_validation_names_each_problem(mutate, needle):
    d = _plan_dict()
    mutate(d)
    with pytest.raises(PlanError) as err:
        plan_from_dict(d, source="p.json")
    msg = str(err.value)
    assert needle in msg, msg
    assert "\n" not in msg and msg.startswith("p.json: ")


def test_plan_errors_for_files(tmp_path):
    with pytest.raises(PlanError, match="plan file not found"):
        load_plan(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(PlanError, match="not valid JSON"):
        load_plan(bad)


def test_atomic_write_leaves_old_file_on_failure(tmp_path, monkeypatch):
    path = tmp_path / "plan.json"
    plan = make_plan(S, MAP, _feasible_schedule(), {})
    plan.save(path)
    before = path.read_bytes()
    import uav_twin.twin.model.io as tio

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(tio.os, "replace", boom)
    with pytest.raises(OSError):
        plan.save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["plan.json"]


def test_mapping_roundtrip_and_validation(tmp_path):
    p = tmp_path / "m.json"
    MAP.save(p)
    m = load_mapping(p)
    assert m == ServiceMap(MAP.total_users, MAP.served_users, MAP.waypoints, MAP.meta)
    d = MAP.to_dict()
    d["waypoints"][5][2] = [[0.0, 0.0]]
    with pytest.raises(PlanError, match=r"waypoints\[5\]\[2\]: expected 2"):
        ServiceMap.from_dict(d)
    d = MAP.to_dict()
    d["served_users"][9][3] = 10_000
    with pytest.raises(PlanError, match="serves more users than total_users"):
        ServiceMap.from_dict(d)


def test_plan_format_constant():
    assert plan_schema()["properties"]["format"]["const"] == PLAN_FORMAT


def test_level_legs_to_p2_positions_are_in_the_prediction():
    from uav_twin.missions.plan import level_distances
    from uav_twin.twin.model.physics import hover_power, level_flight_power

    s = S.override(**{"fleet.n_uavs": 2})
    sched = np.array([[1, 0], [1, 1], [2, 1], [0, 1]])
    wps = [[[300.0, 400.0]], [[300.0, 400.0], [10.0, 100.0]], [[0.0, -200.0]], [[0.0, -200.0]]]
    d = level_distances(s, sched, wps)
    # UAV 0 flies 500 m from home (0, 0); UAV 1 from home (10, 0) to (10, 100), then to (0, -200).
    assert d[:, 0] == pytest.approx([500.0, 0.0, 0.0, 0.0])
    assert d[:, 1] == pytest.approx([0.0, 100.0, np.hypot(10.0, 300.0), 0.0])
    base = evaluate(s, sched, [[0, 1, 2]] * 4, [2] * 4)
    legs = evaluate(s, sched, [[0, 1, 2]] * 4, [2] * 4, level_m=d)
    saved = (hover_power(s) - level_flight_power(s)) * 500.0 / s.airframe.v_lv / 3600
    assert saved > 0
    assert legs.battery_end_wh[0, 0] - base.battery_end_wh[0, 0] == pytest.approx(saved)
    assert legs.consumption_wh.sum() < base.consumption_wh.sum()
