"""The city-scale scenario: it loads by name, P2 scores each step on a window (the curve is the exact
association's and never falls), and P3's exact planner solves it for a short horizon with a flow
that does not grow with the fleet."""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest

from uav_twin.policies.common.problem import make_problem
from uav_twin.policies.exact.flow import build_flow
from uav_twin.policies.exact.solve import solve_exact
from uav_twin.policies.p2.city import city_curve, is_city
from uav_twin.policies.p2.mapping import compute_mapping, hour_curve
from uav_twin.policies.p2.placement import greedy_curve, quiet_spots
from uav_twin.policies.p2.users import hour_users
from uav_twin.twin.model.errors import ScenarioError
from uav_twin.twin.model.physics import SERVE
from uav_twin.twin.model.radio import RadioModel, associate
from uav_twin.twin.model.scenario import Scenario, load_scenario

CITY = load_scenario("city")


def test_the_city_loads_by_name_with_ten_times_the_users_over_25_times_the_area():
    paper = load_scenario("paper")
    assert paper == Scenario()
    assert CITY.fleet.n_uavs == 150 and CITY.radio.area_m == 5 * paper.radio.area_m
    assert CITY.users.per_hour == tuple(10 * u for u in paper.users.per_hour)
    assert CITY.battery == paper.battery and CITY.airframe == paper.airframe  # the paper's physics
    assert is_city(RadioModel.from_scenario(CITY)) and not is_city(RadioModel.from_scenario(paper))
    with pytest.raises(ScenarioError, match="shipped scenario: paper, city"):
        load_scenario("town")


def test_a_small_city_curve_is_the_exact_association_and_never_falls():
    s = Scenario().override(
        **{"radio.area_m": 5000.0, "users.per_hour": (0,) * 9 + (600,) + (0,) * 14, "fleet.n_uavs": 14}
    )
    model = RadioModel.from_scenario(s)
    assert is_city(model)
    users = hour_users(s, 9)
    r = hour_curve(s, 9, 14)  # the default optimiser takes the windowed steps on a city
    assert len(r.served) == 15 and r.served[0] == 0
    for m in range(15):
        P = np.asarray(r.positions[m]).reshape(-1, 2)
        assert P.shape == (m, 2) and (np.abs(P) <= model.half_area_m + 1e-9).all()
        assert r.served[m] == int(associate(users, P, model).served)
    assert all(b >= a for a, b in itertools.pairwise(r.served))
    assert r.served[14] >= 0.85 * len(users)
    # as good as the whole-area optimiser here, within a few users
    whole = greedy_curve(users, 14, model, seed=1)
    assert r.served[14] >= whole.served[14] - 0.03 * len(users)
    paper = Scenario().override(**{"users.per_hour": s.users.per_hour})
    u1, m1 = hour_users(paper, 9), RadioModel.from_scenario(paper)
    assert hour_curve(paper, 9, 4).served == greedy_curve(u1, 4, m1, seed=paper.users.seed * 100 + 9).served
    assert city_curve(u1, 4, m1).served[4] > 0


def test_quiet_spots_keep_two_radii_apart_where_they_can():
    model = RadioModel.from_scenario(CITY)
    users = hour_users(CITY, 5)
    P = quiet_spots(users, model, 10)
    d = np.linalg.norm(P[:, None] - P[None], axis=2) + np.eye(10) * 1e9
    assert P.shape == (10, 2) and d.min() >= 2 * model.coverage_radius_m - 1e-6


def test_the_city_p3_solves_a_short_horizon_and_its_flow_does_not_grow_with_n():
    T = 6  # 00:00-06:00: hour 5 has the city's first 590 users
    s = CITY.override(**{"fleet.n_hours": T, "users.per_hour": CITY.users.per_hour[:T]})
    mapping = compute_mapping(s, hours=[5])
    assert mapping.max_uavs == 150 and mapping.meta["city"]
    prob = make_problem(s, mapping)
    res = solve_exact(prob, bin_wh=10.0, time_limit=60.0, bound=False, explain=False)
    assert res.status in ("optimal", "time_limit") and res.schedule is not None
    ev = prob.evaluate(res.schedule)
    assert ev.feasible and res.objective == pytest.approx(float(ev.objective))
    serving = int((res.schedule[5] == SERVE).sum())
    assert mapping.served_users[5][serving] >= s.service.p_min * mapping.total_users[5]
    small = make_problem(s.override(**{"fleet.n_uavs": 17}), mapping)
    arcs = [build_flow(p, bin_wh=10.0, rounding="floor").n_arcs for p in (small, prob)]
    assert arcs[0] == arcs[1]  # the time-expanded graph is the same for 17 and 150 UAVs


def _cli(*args: str) -> subprocess.CompletedProcess:
    argv = [sys.executable, "-m", "uav_twin", *args]
    return subprocess.run(argv, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("scenario", "check", "--scenario", "town"), "shipped scenario: paper, city"),
        (("p2", "--scenario", "city", "--workers", "0", "--out", "m.json"), "--workers: expected at least 1"),
        (("run", "--twin-shards", "0", "--out", "x.mcap"), "--twin-shards: expected 1 to 16"),
        (("plan", "--scenario", "city", "--out", "p.json"), "made for a 2000 m area"),
    ],
)
def test_bad_city_options_exit_2_with_one_line(tmp_path, args, needle):
    r = _cli(*(a if not a.endswith((".json", ".mcap")) else str(tmp_path / a) for a in args))
    err = r.stderr.strip()
    assert r.returncode == 2 and needle in err and len(err.splitlines()) == 1, (r.stdout, err)
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_the_city_checks_and_shows_by_name():
    r = _cli("scenario", "show", "--scenario", "city")
    assert r.returncode == 0 and "radio.area_m" in r.stdout and "10000" in r.stdout
