"""Autopilot dialects: how the plan flies on PX4 and on ArduPilot, one table each.

:func:`dialect_for` picks the table from a vehicle's HEARTBEAT.autopilot (the twin is whatever it
claims); :func:`uav_mission` / :func:`plan_missions` turn a plan into each UAV's mission items on it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from uav_twin.missions.dialects.ardupilot import ARDUPILOT
from uav_twin.missions.dialects.base import BOOT, SECONDS, TIME_OF_DAY, UTC, Dialect, Param
from uav_twin.missions.dialects.px4 import PX4
from uav_twin.missions.items import MissionItem, home_xy, uav_legs
from uav_twin.twin.emulator.personality import personality
from uav_twin.twin.model.errors import UavTwinError

DIALECTS: dict[int, Dialect] = {PX4.autopilot: PX4, ARDUPILOT.autopilot: ARDUPILOT}
BY_NAME: dict[str, Dialect] = {d.name: d for d in DIALECTS.values()}
DEFAULT = PX4  # what the twin claims unless told otherwise

__all__ = [
    "ARDUPILOT",
    "BOOT",
    "BY_NAME",
    "DEFAULT",
    "DIALECTS",
    "PX4",
    "SECONDS",
    "TIME_OF_DAY",
    "UTC",
    "Dialect",
    "Param",
    "dialect_for",
    "flown_by_twin",
    "plan_missions",
    "uav_mission",
]


def dialect_for(autopilot: int, vehicle: str = "the vehicle") -> Dialect:
    """The dialect of a vehicle whose HEARTBEAT.autopilot is ``autopilot``; one line if none fits."""
    d = DIALECTS.get(int(autopilot))
    if d is None:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        e = mavlink.enums["MAV_AUTOPILOT"].get(int(autopilot))
        name = e.name if e is not None else str(autopilot)
        raise UavTwinError(
            f"{vehicle}'s autopilot is {name}: uav-twin flies PX4 and ArduPilot vehicles "
            "(connect one of those, or the twin)"
        )
    return d


def flown_by_twin(d: Dialect, timing: str) -> Dialect:
    """``d`` for the twin's vehicles flying with ``timing`` ("ideal" | "autopilot"): the reach times
    expected are what that twin flies."""
    p = personality(d.name)
    if timing == "autopilot":
        return dataclasses.replace(d, timing=p.timing)
    return dataclasses.replace(d, timing=p.timing.ideal())


def uav_mission(
    plan: Any,
    uav: int,
    dialect: Dialect = DEFAULT,
    first_hour: int = 0,
    end_hour: int | None = None,
    start_s: float | None = None,
    utc_offset_s: float = 0.0,
) -> list[MissionItem]:
    """UAV ``uav``'s mission on ``dialect`` for hours ``first_hour`` .. ``end_hour`` - 1, starting at
    ``start_s`` (simulated s since 00:00 local time of the plan's day; default the window's start).
    ``utc_offset_s``: the vehicle's UTC minus the plan's (a clock shift); the plan's day starts at
    local midnight, so a wait for a time of day adds that midnight's UTC time of day."""
    from uav_twin.twin.model.solar import site_midnight_unix

    site = plan.scenario.site
    midnight_tod = site_midnight_unix(site.date, site.timezone) % 86400.0
    t0 = float(first_hour * 3600.0 if start_s is None else start_s)
    legs = uav_legs(plan, uav, first_hour, end_hour, start_s=t0 if first_hour else math.inf)
    return dialect.render(legs, plan.origin, home_xy(plan.scenario, uav), t0, utc_offset_s + midnight_tod)


def plan_missions(plan: Any, dialect: Dialect = DEFAULT, **window: Any) -> list[list[MissionItem]]:
    """Every UAV's mission on ``dialect`` (one dialect for the fleet; see :func:`uav_mission`)."""
    return [uav_mission(plan, i, dialect, **window) for i in range(plan.n_uavs)]
