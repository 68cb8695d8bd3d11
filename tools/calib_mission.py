"""The calibration flight (``uav-twin calibrate --mission``): a short plan (plan.json format) whose flight
has every phase the fit needs, at the scenario's own levels and speeds, for ``uav-twin run`` to fly first.

One UAV, hours from 00:00 local: on the ground in hour 0; at 01:00 it takes off to the serving level
(a climb at ``airframe.v_up``) and flies a level leg of :data:`LEG_S` seconds at ``airframe.v_lv`` to its
serving position, where it hovers; at 02:00 it climbs to the charging level and hovers; at 03:00 it
descends (``airframe.v_dn``) and lands.  Night hours: no harvest mixes with the power drawn.  Flown with
``run --plan cal.plan.json --hours 1-3:MM`` (:func:`mission_window`), its log is what ``uav-twin
calibrate LOG`` fits.
"""

from __future__ import annotations

import math

from uav_twin.missions.plan import Plan, make_plan
from uav_twin.twin.model.mapping import ServiceMap
from uav_twin.twin.model.scenario import Scenario

SCHEDULE = ((0,), (1,), (2,), (0,))  # [T][N]: ground, serve (climb, level leg, hover), charge, land
LEG_S = 60.0  # the level leg's duration at airframe.v_lv, s
LAND_MARGIN_S = 300.0  # the window runs on after the last descent's nominal end (landing, settling), s


def calibration_plan(base: Scenario) -> Plan:
    """The calibration flight at ``base``'s levels and speeds (its fleet cut to one UAV over
    :data:`SCHEDULE`'s hours; no users to serve, clear sky)."""
    T = len(SCHEDULE)
    s = base.override(
        **{
            "fleet.n_uavs": 1,
            "fleet.n_hours": T,
            "users.per_hour": (0,) * T,
            "solar.cloud_factor": (),
            "battery.initial_wh": base.battery.capacity_wh,
        }
    )
    x0, y0 = s.home_xy(0)
    leg = (round(x0 + LEG_S * s.airframe.v_lv, 3), round(y0, 3))
    waypoints = tuple(((), (leg,)) for _ in range(T))  # [T][m serving][m][2]
    mapping = ServiceMap(
        total_users=(0,) * T, served_users=((0.0, 0.0),) * T, waypoints=waypoints, meta={"calibration": True}
    )
    return make_plan(s, mapping, SCHEDULE, generator={"policy": "calibration", "leg_s": LEG_S})


def mission_window(plan: Plan) -> str:
    """The ``--hours`` that fly the whole calibration flight: from 01:00 to the landing's end."""
    s = plan.scenario
    last = len(SCHEDULE) - 1
    descent_s = (s.levels.charge - s.levels.ground) / s.airframe.v_dn
    end_min = math.ceil((descent_s + LAND_MARGIN_S) / 60.0)
    return f"1-{last}:{end_min:02d}" if end_min < 60 else f"1-{last + 1}"
