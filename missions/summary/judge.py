"""The summary's judgements of a day against its plan: at each hour's end, a battery off the plan's
prediction or a UAV off its scheduled level; an item reached late; per hour the service floor and
sustainability; per UAV the battery within tolerance.  Deviation events are (log level, text)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uav_twin.missions.items import COMMAND_NAMES, MissionItem, level_of_alt
from uav_twin.missions.summary.schema import BATTERY_TOL_FRAC, LATE_TOL_S, LOG_WARN
from uav_twin.missions.summary.series import HourSeries
from uav_twin.twin.model import physics

Event = tuple[int, str]


def battery_off_plan(
    uav: int, b: int, n_hours: int, batt: HourSeries, pred_batt: Any, cap: float
) -> list[Event]:
    """A warning when ``uav``'s battery at boundary ``b`` (the end of hour ``b - 1``, seen: not inside a
    telemetry gap) is off the plan's prediction by more than :data:`BATTERY_TOL_FRAC` of ``cap`` (Wh)."""
    h = b - 1
    if not 0 <= h < n_hours:
        return []
    meas = batt.at_b[b]
    pred = float(pred_batt[h][uav])
    if b not in batt.gaps and math.isfinite(meas) and abs(meas - pred) > BATTERY_TOL_FRAC * cap:
        return [
            (
                LOG_WARN,
                f"uav{uav}: battery {meas:.1f} Wh at end of hour {h}, plan predicted {pred:.1f} Wh "
                f"({(meas - pred) / cap * 100:+.1f} % of capacity)",
            )
        ]
    return []


def level_off_plan(
    scenario: Any, uav: int, b: int, n_hours: int, alt: HourSeries, schedule: Any
) -> list[Event]:
    """A warning when ``uav``'s altitude at boundary ``b`` (seen) is not the level ``schedule`` has for
    hour ``b - 1``."""
    h = b - 1
    if not 0 <= h < n_hours:
        return []
    if b in alt.gaps:
        return []  # not observed (a silent link across the hour's end)
    lv = level_of_alt(scenario, alt.at_b[b])
    want = int(schedule[h][uav])
    if lv != want:
        names = physics.LEVEL_NAMES
        got = names[lv] if lv >= 0 else f"{alt.at_b[b]:.0f} m"
        return [(LOG_WARN, f"uav{uav}: at {got} at end of hour {h}, plan says {names[want]}")]
    return []


def is_late(item: MissionItem, t: float) -> bool:
    """Is ``item``, reached at ``t`` (sim s), more than :data:`LATE_TOL_S` after its expected time?"""
    return t > item.expect_s + LATE_TOL_S


def late_event(uav: int, seq: int, item: MissionItem, t: float) -> Event:
    """The warning of ``uav``'s item ``seq`` reached late at ``t`` (sim s)."""
    return (
        LOG_WARN,
        f"uav{uav}: item {seq} {COMMAND_NAMES.get(item.command, item.command)} "
        f"reached {t - item.expect_s:.0f} s late (hour {item.hour})",
    )


def service_ok(served: float, total: float, p_min: float) -> bool:
    """Did an hour serve at least ``p_min`` of its ``total`` users?"""
    return bool(served >= p_min * total - 1e-9)


def sustainable(batt: np.ndarray, e_min: np.ndarray, cap: float) -> bool:
    """Is every battery (Wh, [N]) at an hour's end at least the E_min of its scheduled action, within
    :data:`BATTERY_TOL_FRAC` of ``cap``?"""
    return bool(np.all(batt >= e_min - BATTERY_TOL_FRAC * cap))


def within_tol(dev: np.ndarray, cap: float) -> bool:
    """Is every battery deviation from the plan (Wh, the hours seen) known and within
    :data:`BATTERY_TOL_FRAC` of ``cap``?"""
    return bool(not np.isnan(dev).any() and np.all(np.abs(dev) <= BATTERY_TOL_FRAC * cap))


def max_abs(dev: np.ndarray) -> float:
    """The largest ``|dev|`` that is known (NaN when none is)."""
    return np.nanmax(np.abs(dev)) if not np.isnan(dev).all() else math.nan
