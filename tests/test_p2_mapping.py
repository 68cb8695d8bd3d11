"""P2: users, the default optimiser, the shipped default mapping and its calibration."""

from __future__ import annotations

import numpy as np
import pytest

from uav_twin.policies.p2 import DEFAULT_MAPPING_PATH, default_mapping
from uav_twin.policies.p2.calibrate import TARGET_MIN_SERVING
from uav_twin.policies.p2.mapping import compute_mapping, hour_curve
from uav_twin.policies.p2.placement import greedy_curve, grow_curve, quiet_spots, upper_bound
from uav_twin.policies.p2.users import hotspot_centres, hour_users
from uav_twin.twin.model.evaluate import min_serving
from uav_twin.twin.model.mapping import load_mapping
from uav_twin.twin.model.radio import RadioModel, associate
from uav_twin.twin.model.scenario import Scenario

S = Scenario()


def test_users_are_reproducible_from_the_seed_and_inside_the_area():
    a, b = hour_users(S, 9), hour_users(S, 9)
    assert a.shape == (S.users.per_hour[9], 2) and np.array_equal(a, b)
    assert not np.array_equal(a, hour_users(S.override(**{"users.seed": 7}), 9))
    assert not np.array_equal(a[:50], hour_users(S, 10)[:50])
    assert (np.abs(a) <= S.radio.area_m / 2).all()
    assert hour_users(S, 0).shape == (0, 2)


def test_hotspot_share_sits_near_the_centres():
    s = S.override(**{"users.per_hour": (0,) * 9 + (1000,) + (0,) * 14})
    users, c = hour_users(s, 9), hotspot_centres(s, 9)
    assert len(c) == 10
    d = np.min(np.linalg.norm(users[:, None] - c[None], axis=2), axis=1)
    n_hot = round(s.users.hotspot_share * 1000)
    assert (d[:n_hot] < 4.5 * s.users.hotspot_sigma_m).mean() > 0.999  # the share p, near a centre
    uni = users[n_hot:]  # the rest, uniform over the 2 km square: std 2000 / sqrt(12) = 577 m
    assert len(uni) == 100 and np.allclose(uni.std(axis=0), 577, rtol=0.2)


def test_shipped_mapping_is_valid_and_matches_the_default_scenario():
    mp = load_mapping(DEFAULT_MAPPING_PATH)
    assert mp.n_hours == 24 and mp.max_uavs == 17
    assert mp.total_users == S.users.per_hour
    A = mp.served_array()
    assert (np.diff(A, axis=1) >= 0).all(), "served users must not decrease with m"
    for t in range(24):
        for m in range(18):
            assert len(mp.waypoints[t][m]) == m
            if m:
                P = np.asarray(mp.waypoints[t][m])
                assert (np.abs(P) <= S.radio.area_m / 2 + 1e-6).all()


def test_shipped_mapping_reaches_the_authors_min_serving_profile():
    mp = default_mapping()
    got = min_serving(mp.served_array(), mp.total_users, S.service.p_min)
    assert got.tolist() == list(TARGET_MIN_SERVING)


@pytest.mark.parametrize("t", [5, 9])
def test_shipped_waypoints_serve_what_the_mapping_says(t):
    mp = default_mapping()
    model = RadioModel.from_scenario(S)
    users = hour_users(S, t)
    for m in (1, 3, 6, 10):
        P = np.asarray(mp.waypoints[t][m])
        assert int(associate(users, P, model).served) == mp.served_users[t][m]


def test_shipped_mapping_is_what_the_optimiser_computes_from_the_seed():
    mp = default_mapping()
    fix = "regenerate it: uav-twin p2 --out policies/data/default_mapping.json"
    r5 = hour_curve(S, 5, 17)
    assert [float(v) for v in r5.served] == list(mp.served_users[5]), fix
    r9 = hour_curve(S, 9, 6)  # the first m rows do not depend on n_max
    assert [float(v) for v in r9.served] == list(mp.served_users[9][:7]), fix


def test_greedy_curve_is_monotone_and_below_the_upper_bound():
    s = S.override(**{"radio.rbs_per_uav": 20})
    model = RadioModel.from_scenario(s)
    for seed in (1, 2):
        users = np.random.default_rng(seed).uniform(-1000, 1000, size=(120, 2))
        r = greedy_curve(users, 6, model, seed=seed)
        assert all(b >= a for a, b in zip(r.served, r.served[1:], strict=False))
        for m in range(7):
            assert r.served[m] <= upper_bound(users, m, model)
            assert r.positions[m].shape == (m, 2)


def test_a_step_that_would_lose_users_keeps_m_minus_1_and_a_uav_that_covers_nobody():
    model = RadioModel.from_scenario(S)
    users = hour_users(S, 9)
    one = greedy_curve(users, 1, model).positions[1]
    n1 = int(associate(users, one, model).served)

    def add_one(m: int, P: np.ndarray) -> tuple[np.ndarray | None, int, int]:
        if m == 1:
            return one, n1, 1
        return (None, -1, 1) if m == 2 else (np.vstack([P, P[:1]]), 0, 1)  # nothing / a loss

    r = grow_curve(users, 4, model, add_one)
    assert r.served == [0, n1, n1, n1, n1] and r.evaluations == 4 and not r.notes
    spares = quiet_spots(users, model, 3)
    for m in (2, 3, 4):
        assert np.array_equal(r.positions[m][:-1], r.positions[m - 1])
        assert np.array_equal(r.positions[m][-1], spares[m - 2])
        assert np.linalg.norm(users - r.positions[m][-1], axis=1).min() > model.coverage_radius_m


def test_compute_mapping_small_scenario_reproducible():
    s = S.override(**{"fleet.n_hours": 3, "users.per_hour": (0, 40, 90), "fleet.n_uavs": 4})
    a, b = compute_mapping(s), compute_mapping(s)
    assert a.served_users == b.served_users and a.waypoints == b.waypoints
    assert a.total_users == (0, 40, 90) and a.served_users[0] == (0.0,) * 5
    assert a.to_dict()["format"] == "uav-twin.mapping/1"


def test_random_and_best_methods_give_full_curves():
    import torch

    torch.set_num_threads(1)
    rnd = hour_curve(S, 6, 3, "random")
    assert len(rnd.served) == 4 and all(len(p) == m for m, p in enumerate(rnd.positions))
    best = hour_curve(S, 6, 2, "best", ddpg_steps=60)
    greedy = hour_curve(S, 6, 2)
    assert all(b >= g for b, g in zip(best.served, greedy.served, strict=True))
