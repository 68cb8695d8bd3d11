"""twin.model.physics against figures computed by hand from the model's equations, plus properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uav_twin.twin.model import physics as ph
from uav_twin.twin.model.scenario import Scenario

S = Scenario()
TAB = ph.transition_table(S)


def test_hover_and_climb_power_match_hand_figures():
    assert ph.rotor_area(S) == pytest.approx(4 * np.pi * 0.09)
    assert float(ph.level_power(S, 0.0)) == pytest.approx(206.06, abs=0.01)
    assert ph.profile_power(S) == pytest.approx(16.37, abs=0.01)
    assert ph.hover_power(S) == pytest.approx(227.42, abs=0.01)
    assert ph.climb_power(S) == pytest.approx(423.42, abs=0.01)
    # Vertical power W * v_vt is negative while descending (assumption A2).
    assert ph.descent_power(S) == pytest.approx(227.42 - 49.0 * 4.0, abs=0.01)


def test_level_flight_reduces_induced_power_and_vectorises():
    v = np.array([0.0, 3.0, 6.0, 12.0])
    p = ph.level_power(S, v)
    assert p.shape == (4,)
    assert np.all(np.diff(p) < 0)
    assert ph.total_power(S, v, np.zeros(4)).shape == (4,)


def test_profile_drag_switch_is_the_authors_variant():
    s = S.override(**{"airframe.profile_drag": False})
    assert ph.profile_power(s) == 0.0
    assert ph.hover_power(s) == pytest.approx(206.06 + 5.0, abs=0.01)


def test_e_min_per_level():
    e = ph.e_min(S, np.array([0, 1, 2]))
    assert e == pytest.approx([41.17, 32.34, 0.0], abs=0.01)


def test_irradiance_and_harvest_power():
    assert ph.irradiance(S, [6.0, 12.0, 18.0]) == pytest.approx([0.0, 2000.0, 0.0])
    assert float(ph.irradiance(S, 3.0)) == 0.0
    assert float(ph.harvest_power(S, 12.0)) == pytest.approx(500.0)
    # Below K_c the harvest is quadratic in the intensity (Eq. 5).
    t = 6.05
    i = float(ph.irradiance(S, t))
    assert 0 < i < 150
    assert float(ph.harvest_power(S, t)) == pytest.approx(0.25 / 150 * i**2)


def test_harvest_energy_day_and_hour():
    assert float(ph.harvest_energy(S, 0.0, 24.0)) == pytest.approx(3997.1, abs=0.05)
    assert float(ph.harvest_energy(S, 11.0, 12.0)) == pytest.approx(495.4, abs=0.05)
    # Exact integral agrees with fine numerical quadrature of Eq. 5.
    t = np.linspace(5.0, 19.0, 200_001)
    num = np.trapezoid(ph.harvest_power(S, t), t)
    assert float(ph.harvest_energy(S, 5.0, 19.0)) == pytest.approx(num, rel=1e-6)


def test_charging_through_hour_11():
    e_end, stored, used, low = TAB.step(11, 2, 2, 300.0)
    assert stored == pytest.approx(495.4, abs=0.05)
    assert used == pytest.approx(227.4, abs=0.05)
    assert e_end == pytest.approx(300.0 + 495.37 - 227.42, abs=0.01)
    assert low == pytest.approx(300.0)


def test_battery_cap_is_exact_and_harvest_spills():
    e_end, stored, used, _ = TAB.step(11, 2, 2, 500.0)
    assert e_end == pytest.approx(600.0)
    assert stored == pytest.approx(600.0 - 500.0 + used)


def test_transition_table_climb_from_ground_to_charge():
    assert TAB.transit_s[9, 0, 2] == pytest.approx(350.0)
    climb_wh = 350.0 * 423.42 / 3600
    assert TAB.used_wh[9, 0, 2] == pytest.approx(climb_wh + 227.42 * (3600 - 350) / 3600, abs=0.01)
    assert TAB.harvest_wh[9, 0, 2] == pytest.approx(float(ph.harvest_energy(S, 9 + 350 / 3600, 10.0)))
    # The ground costs nothing; serving holds at hover power.
    assert TAB.used_wh[3, 0, 0] == 0.0
    assert TAB.used_wh[3, 1, 1] == pytest.approx(227.42, abs=0.01)
    assert list(TAB.hold_w) == pytest.approx([0.0, 227.42, 227.42], abs=0.01)


def test_charging_pays_is_decided_by_physics():
    pays = ph.charging_pays(S)
    assert pays.shape == (24,)
    assert pays[12] and pays[9] and not pays[6] and not pays[20] and not pays[0]
    # A weaker sun shrinks the window.
    weak = ph.charging_pays(S.override(**{"solar.i_max": 1000.0}))
    assert weak.sum() < pays.sum()


def test_cloud_factor_scales_harvest_per_hour():
    cf = [1.0] * 24
    cf[11] = 0.5
    s = S.override(**{"solar.cloud_factor": cf})
    assert float(ph.harvest_energy(s, 11.0, 12.0)) == pytest.approx(0.5 * 495.37, abs=0.01)
    assert float(ph.harvest_energy(s, 10.0, 13.0)) == pytest.approx(
        float(ph.harvest_energy(S, 10.0, 13.0)) - 0.5 * 495.37, abs=0.01
    )


times = st.floats(min_value=0.0, max_value=48.0, allow_nan=False)


@given(a=times, b=times, c=times)
@settings(max_examples=200, deadline=None)
def test_harvest_energy_is_additive_and_non_negative(a, b, c):
    t0, t1, t2 = sorted((a, b, c))
    whole = float(ph.harvest_energy(S, t0, t2))
    parts = float(ph.harvest_energy(S, t0, t1)) + float(ph.harvest_energy(S, t1, t2))
    assert whole == pytest.approx(parts, abs=1e-7)
    assert float(ph.harvest_energy(S, t0, t1)) >= -1e-12
    assert float(ph.harvest_power(S, t1)) >= 0.0


@given(
    t=st.integers(0, 23),
    a=st.integers(0, 2),
    b=st.integers(0, 2),
    e0=st.floats(min_value=0.0, max_value=600.0, allow_nan=False),
)
@settings(max_examples=300, deadline=None)
def test_battery_never_above_capacity_and_matches_fine_integration(t, a, b, e0):
    e_end, stored, _used, low = TAB.step(t, a, b, e0)
    assert e_end <= 600.0 + 1e-9
    assert stored >= -1e-9
    assert low <= min(e0, e_end) + 1e-9
    # Brute-force the hour in 1 s steps with clipping at capacity.
    tr = TAB.transit_s[t, a, b]
    secs = np.arange(3600) + 0.5
    p_use = np.where(secs < tr, TAB.used_wh[t, a, b] * 0 + _transit_power(a, b), TAB.hold_w[b])
    p_h = np.where((secs >= tr) & (b == 2), ph.harvest_power(S, t + secs / 3600), 0.0)
    e = e0
    for net in (p_h - p_use) / 3600:
        e = min(600.0, e + net)
    assert e_end == pytest.approx(e, abs=0.05)


def _transit_power(a: int, b: int) -> float:
    if b > a:
        return ph.climb_power(S)
    if b < a:
        return ph.descent_power(S)
    return 0.0
