"""``uav-twin replay LOG.mcap``: the summary from the log alone, plots, and Foxglove streaming.

The plan is read from the log's ``plan.json`` attachment (or its ``plan`` metadata); the
telemetry from its ``/uav<i>/mavlink/*`` channels is fed, in file order, to the same
:class:`missions.summary.DaySummary` the live run used, so the two summaries are equal.  A
truncated log (a killed run) replays up to its last whole chunk, with a warning.

By job: reading the log back and recomputing the summary (:mod:`tools.replay_read`), the deviation
check (:mod:`tools.replay_check`), the plots (:mod:`tools.replay_plots`), the Foxglove server
(:mod:`tools.foxglove_serve`) and layout (:mod:`tools.foxglove_layout`); here, what the command
writes and prints.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from uav_twin.missions.summary import format_summary as _format_day
from uav_twin.tools.foxglove_layout import foxglove_layout, layout_for_log, write_log_layout
from uav_twin.tools.foxglove_serve import serve
from uav_twin.tools.replay_check import DeviationCheck, check_deviation, comparable
from uav_twin.tools.replay_plots import write_plots
from uav_twin.tools.replay_read import Replay, replay_log
from uav_twin.twin.model.io import atomic_write_text


def format_summary(summary: dict[str, Any]) -> str:
    """The executor's table, plus the deviation check's line(s) where the summary holds one."""
    text = _format_day(summary)
    dc = summary.get("deviation_check")
    if dc:
        chk = DeviationCheck(
            dc["forecasts_checked"], dc["replan_forecasts_checked"], dc["states_checked"], dc["mismatches"]
        )
        text += "\n" + chk.line()
    return text


def write_replay_outputs(rep: Replay, out_dir: str | Path) -> Path:
    """``summary.json`` (the replayed summary) in ``out_dir``; returns its path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    p = out / "summary.json"
    atomic_write_text(p, json.dumps(rep.summary, indent=1) + "\n")
    return p


__all__ = [
    "DeviationCheck",
    "Replay",
    "check_deviation",
    "comparable",
    "format_summary",
    "foxglove_layout",
    "layout_for_log",
    "replay_log",
    "serve",
    "write_log_layout",
    "write_plots",
    "write_replay_outputs",
]
