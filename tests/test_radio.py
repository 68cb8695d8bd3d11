"""The radio model and the two-stage association (twin.model.radio) on small hand-made cases."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from uav_twin.twin.model.radio import RadioModel, associate
from uav_twin.twin.model.scenario import Scenario

S = Scenario()


def _model(**radio) -> RadioModel:
    return RadioModel.from_scenario(S.override(**{f"radio.{k}": v for k, v in radio.items()}))


def test_power_gain_is_ten_to_minus_pl_over_ten():
    m = _model()
    d = 300.0
    pl = 20 * math.log10(4 * math.pi * 2e9 * d / 299_792_458.0) + 1.0
    assert math.isclose(float(m.path_loss_db(d)), pl, rel_tol=1e-12)
    assert math.isclose(float(m.power_gain(d)), 10 ** (-pl / 10), rel_tol=1e-12)


def test_rbs_follow_eq1_with_interference():
    m = _model()
    users = np.array([[0.0, 0.0]])
    uavs = np.array([[100.0, 0.0], [-250.0, 0.0]])  # both cover the user
    a = associate(users, uavs, m)
    g = [float(m.power_gain(math.hypot(x, 300.0))) for x in (100.0, 250.0)]
    sinr = m.tx_psd_w_hz * g[0] / (m.noise_psd_w_hz + m.tx_psd_w_hz * g[1])
    need = math.ceil(1e6 / (180e3 * math.log2(1 + sinr)))
    assert a.uav[0] == 0 and a.rbs[0] == need
    assert math.isclose(a.sinr_db[0], 10 * math.log10(sinr), rel_tol=1e-9)


def test_user_between_two_uavs_takes_the_better_sinr():
    m = _model()
    users = np.array([[0.0, 0.0]])
    for uavs, best in (([[-300.0, 0.0], [200.0, 0.0]], 1), ([[-150.0, 0.0], [350.0, 0.0]], 0)):
        assert associate(users, np.array(uavs), m).uav[0] == best


def test_full_uav_rejects_its_worst_sinr_requester_who_lands_on_its_second_choice():
    m = _model(rbs_per_uav=3, min_rate_bps=1e5)  # every user needs 1 RB; UAV A holds 3
    users = np.array([[0.0, 0.0], [30.0, 0.0], [60.0, 0.0], [250.0, 0.0]])
    uavs = np.array([[0.0, 0.0], [600.0, 0.0]])  # the last user is covered by both, best by A
    a = associate(users, uavs, m)
    assert a.uav.tolist() == [0, 0, 0, 1]
    assert a.served == 4 and a.rbs_used.tolist() == [3.0, 1.0]


def test_stage_two_round_takes_its_requesters_in_decreasing_sinr():
    # A (3 RBs) fills with its own users; X1 and X2 (best: A) both fall back to B, which has one
    # RB left after its own two users: X2, nearer B (better SINR there), gets it
    m = _model(rbs_per_uav=3, min_rate_bps=1e5)
    users = np.array(
        [[0.0, 0.0], [30.0, 0.0], [60.0, 0.0], [250.0, 0.0], [280.0, 0.0], [600.0, 0.0], [630.0, 0.0]]
    )
    a = associate(users, np.array([[0.0, 0.0], [600.0, 0.0]]), m)
    assert a.uav.tolist() == [0, 0, 0, -1, 1, 1, 1]


def test_rejected_user_with_no_other_uav_stays_unserved():
    m = _model(rbs_per_uav=2, min_rate_bps=1e5)
    users = np.array([[0.0, 0.0], [30.0, 0.0], [200.0, 0.0]])
    a = associate(users, np.array([[0.0, 0.0]]), m)
    assert a.uav.tolist() == [0, 0, -1]


def test_stage_two_admits_only_if_the_second_uav_has_room():
    # user X needs 8 RBs at B under A's interference: admitted with 10 RBs at B, not with 5
    users = np.array([[x, 0.0] for x in np.linspace(0, 60, 9)] + [[250.0, 0.0]])
    uavs = np.array([[0.0, 0.0], [600.0, 0.0]])
    a = associate(users, uavs, _model(rbs_per_uav=10))
    assert a.uav[-1] == 1 and a.rbs[-1] == 8 and (a.uav[:-1] == 0).all()
    b = associate(users, uavs, _model(rbs_per_uav=5))
    assert b.uav[-1] == -1


def test_user_out_of_every_disk_is_never_served():
    m = _model()
    users = np.array([[900.0, 900.0], [0.0, 0.0]])
    a = associate(users, np.array([[0.0, 0.0], [-500.0, -500.0]]), m)
    assert a.uav.tolist() == [-1, 0] and a.covered.tolist() == [False, True]
    assert associate(users, np.zeros((0, 2)), m).served == 0


def test_disk_edge_is_inclusive_and_outside_is_silent():
    m = _model()
    a = associate(np.array([[400.0, 0.0], [400.1, 0.0]]), np.array([[0.0, 0.0]]), m)
    assert a.uav.tolist() == [0, -1]


@settings(max_examples=40, deadline=None)
@given(
    n_users=st.integers(0, 60),
    n_uavs=st.integers(0, 5),
    rbs=st.integers(1, 30),
    seed=st.integers(0, 10_000),
)
def test_association_invariants_and_batch_equals_singles(n_users, n_uavs, rbs, seed):
    m = _model(rbs_per_uav=rbs, area_m=1200.0)
    rng = np.random.default_rng(seed)
    users = rng.uniform(-600, 600, size=(n_users, 2))
    batch = rng.uniform(-600, 600, size=(3, n_uavs, 2))
    ab = associate(users, batch, m)
    for b in range(3):
        a = associate(users, batch[b], m)
        assert a.served == ab.served[b] and (a.uav == ab.uav[b]).all()
        assert (a.rbs_used <= rbs + 1e-9).all()
        served = a.uav >= 0
        assert a.served == served.sum() <= n_users
        if served.any():
            d = np.linalg.norm(users[served] - batch[b][a.uav[served]], axis=1)
            assert (d <= m.coverage_radius_m + 1e-9).all()
        assert not (served & ~a.covered).any()
        used = np.bincount(a.uav[served], weights=a.rbs[served], minlength=n_uavs)
        assert np.allclose(used, a.rbs_used)
