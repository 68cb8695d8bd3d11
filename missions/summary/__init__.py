"""The day's summary: measured against predicted, from telemetry alone.

:class:`DaySummary` is fed the exact fields of every message of :data:`SUMMARY_INPUTS` that goes
into the log, live by the executor and from the log by ``uav-twin replay``, so both compute the same
document (:meth:`DaySummary.result`); :func:`format_summary` prints it as a table.

By role: :mod:`.schema` (the format, inputs, tolerances, event levels), :mod:`.series` (one quantity
of one UAV at the hour boundaries), :mod:`.day` (the per-message feed), :mod:`.judge` (the hour
judgements), :mod:`.blocks` (the document, one function per block), :mod:`.text` (the table).
"""

from uav_twin.missions.summary.blocks import day_records
from uav_twin.missions.summary.day import DaySummary
from uav_twin.missions.summary.schema import (
    BATTERY_TOL_FRAC,
    LATE_TOL_S,
    LOG_ERROR,
    LOG_INFO,
    LOG_WARN,
    MAX_GAP_S,
    SHADOW_TOPIC,
    SUMMARY_FORMAT,
    SUMMARY_INPUTS,
    day_epoch_ns,
    rounded,
    summary_path,
)
from uav_twin.missions.summary.series import HourSeries
from uav_twin.missions.summary.text import format_summary

__all__ = [
    "BATTERY_TOL_FRAC",
    "LATE_TOL_S",
    "LOG_ERROR",
    "LOG_INFO",
    "LOG_WARN",
    "MAX_GAP_S",
    "SHADOW_TOPIC",
    "SUMMARY_FORMAT",
    "SUMMARY_INPUTS",
    "DaySummary",
    "HourSeries",
    "day_epoch_ns",
    "day_records",
    "format_summary",
    "rounded",
    "summary_path",
]
