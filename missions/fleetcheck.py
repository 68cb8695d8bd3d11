"""Before the day: the vehicles must be the plan's fleet (distinct systems, each at its home, each
battery where the window starts it)."""

from __future__ import annotations

import math
import time

from uav_twin.missions import gcs
from uav_twin.missions.events import RunEvents
from uav_twin.missions.items import home_xy, latlon_e7_to_enu
from uav_twin.missions.plan import Plan
from uav_twin.missions.summary import BATTERY_TOL_FRAC, LOG_WARN
from uav_twin.missions.tracking import VehicleState
from uav_twin.twin.model.errors import UavTwinError

HOME_TOL_M = 25.0  # a vehicle this far from the plan's home is another vehicle


def _ask(gs: gcs.GroundStation, links: list[gcs.Link], msgid: int, retries: int, deadline_s: float) -> None:
    """MAV_CMD_REQUEST_MESSAGE ``msgid`` on each of ``links``, all at once."""
    asks = [
        gcs.Command(
            link=lk, command=gcs.mavlink.MAV_CMD_REQUEST_MESSAGE, params=(float(msgid),), retries=retries
        )
        for lk in links
    ]
    gs.run_all(asks, deadline_s=deadline_s)


def _poll_for(gs: gcs.GroundStation, wall_s: float, until=lambda: False) -> None:
    end = time.monotonic() + wall_s
    while not until() and time.monotonic() < end:
        gs.poll(0.05)


def check_fleet(
    gs: gcs.GroundStation,
    states: list[VehicleState],
    plan: Plan,
    start_wh: tuple[float, ...],
    attach: bool,
    events: RunEvents,
) -> None:
    """One line (:class:`UavTwinError`) when the vehicles are not the plan's fleet: not distinct
    systems, a battery that is not the window's start (``start_wh``; not when attaching: mid-day, the
    batteries are what the day made of them), a home not where the plan puts it."""
    ids = [lk.sysid for lk in gs.links]
    if len(set(ids)) != len(ids):
        raise UavTwinError(f"the vehicles are not {len(ids)} distinct systems (system ids {ids})")
    n = len(states)
    known = lambda: sum(st.home is not None for st in states)  # noqa: E731
    if known() < n:  # streams may not flow yet (a paused twin): ask for it
        missing = [lk for lk in gs.links if states[lk.index].home is None]
        _ask(gs, missing, gcs.mavlink.MAVLINK_MSG_ID_HOME_POSITION, 2, 10.0)
    _poll_for(gs, 2.0, lambda: known() >= n)
    for st in states:
        if st.home is None:
            events.event(
                LOG_WARN, f"uav{st.index}: no HOME_POSITION; cannot check that it is the plan's uav{st.index}"
            )
    if attach:
        return
    # the battery the plan starts from (vehicles that publish BATT_WH: the twin)
    unknown = [lk for lk in gs.links if math.isnan(states[lk.index].battery_wh)]
    if unknown:
        _ask(gs, unknown, gcs.mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 1, 5.0)
        _poll_for(gs, 0.3)
    cap = plan.scenario.battery.capacity_wh
    for st, want in zip(states, start_wh, strict=True):
        b = st.battery_wh
        if not math.isnan(b) and abs(b - want) > BATTERY_TOL_FRAC * cap:
            raise UavTwinError(
                f"the plan's scenario does not fit the vehicles: vehicle {st.index} starts with {b:.1f} Wh, "
                f"the plan's uav{st.index} with {want:.1f} Wh"
            )
    _check_homes(states, plan)


def _check_homes(states: list[VehicleState], plan: Plan) -> None:
    s = plan.scenario
    for st in states:
        if st.home is None:
            continue
        e, n = latlon_e7_to_enu(*st.home, plan.origin)
        hx, hy = home_xy(s, st.index)
        if math.hypot(e - hx, n - hy) > HOME_TOL_M:
            raise UavTwinError(
                f"the plan's fleet does not fit the vehicles: vehicle {st.index} is at home "
                f"{e:.0f} m E {n:.0f} m N of "
                f"the plan's origin, the plan puts uav{st.index} at {hx:.0f} m E {hy:.0f} m N"
            )
