"""The summary document's format and the constants both its writers (the live executor and
``uav-twin replay``) share: the messages it reads, its tolerances, event levels, its file's place."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from uav_twin.missions.plan import Plan

SUMMARY_FORMAT = "uav-twin.summary/1"
#: MAVLink messages the summary reads (live and in replay)
SUMMARY_INPUTS = (
    "NAMED_VALUE_FLOAT",
    "GLOBAL_POSITION_INT",
    "MISSION_ITEM_REACHED",
    "BATTERY_STATUS",
    "MISSION_CURRENT",  # items whose MISSION_ITEM_REACHED was lost on a lossy link
    "EXTENDED_SYS_STATE",  # a landing that sends no MISSION_ITEM_REACHED (ArduCopter's last NAV_LAND)
    "TWIN_BATTERY",  # the executor's energy shadow of a vehicle that reports no battery energy
)
#: the log topic of the energy shadow (``/uav<i>/twin/battery``): BATT_WH, E_HARV, E_USED as the twin's
SHADOW_TOPIC = "twin/battery"
BATTERY_TOL_FRAC = 0.01  # deviation warning: 1 % of capacity
LATE_TOL_S = 60.0  # an item reached more than this after its expected time is late (sim s)
MAX_GAP_S = 120.0  # telemetry gap (sim s) across an hour boundary beyond which that boundary is not observed
LOG_INFO, LOG_WARN, LOG_ERROR = 2, 3, 4


def day_epoch_ns(plan: Plan) -> int:
    """Unix time (ns) of the plan's hour 0: 00:00 local time of ``site.date`` in ``site.timezone``."""
    from uav_twin.twin.model.solar import site_midnight_unix

    site = plan.scenario.site
    return round(site_midnight_unix(site.date, site.timezone)) * 1_000_000_000


def rounded(v: Any, nd: int = 4) -> float | None:
    """``v`` rounded to ``nd`` digits, or None when it is not finite (strict JSON)."""
    v = float(v)
    return None if not math.isfinite(v) else round(v, nd)


def summary_path(log_path: str | Path) -> Path:
    """``summary.json`` beside the log."""
    return Path(log_path).parent / "summary.json"
