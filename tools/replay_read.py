"""A run's MCAP log read back (:func:`replay_log`): the plan from its ``plan.json`` attachment (or its
``plan`` metadata), the telemetry of its ``/uav<i>/mavlink/*`` channels and energy shadow fed, in file
order, to the same :class:`missions.summary.DaySummary` the live run used, so the two summaries are
equal.  A truncated log (a killed run) is read up to its last whole chunk.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uav_twin.missions.items import item_from_dict
from uav_twin.missions.mcaplog import LogReader
from uav_twin.missions.plan import Plan, plan_from_dict
from uav_twin.missions.summary import SHADOW_TOPIC, SUMMARY_INPUTS, DaySummary
from uav_twin.tools.replay_check import DeviationCheck, check_deviation
from uav_twin.twin.model.errors import PlanError, UavTwinError

_TOPIC = re.compile(r"/uav(\d+)/mavlink/([A-Z0-9_]+)$")
_SHADOW = re.compile(r"/uav(\d+)/" + re.escape(SHADOW_TOPIC) + "$")
_MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass
class Replay:
    """A log read back: the summary recomputed from it, the plan and :class:`DaySummary` behind it, the
    live run's summary (from the log's metadata, None when the run did not end), the reader's
    truncation message (None: a whole file), the messages and the count per topic."""

    summary: dict[str, Any]
    plan: Plan
    day: DaySummary
    live_summary: dict[str, Any] | None
    truncated: str | None
    messages: int
    topics: dict[str, int] = field(default_factory=dict)
    events: list[tuple[int, int, str]] = field(default_factory=list)  # (t_ns, level, text)
    deviation_check: DeviationCheck | None = None  # None: the log's summary holds no deviation block


def _plan_of(reader: LogReader, path: Path) -> Plan:
    raw = reader.attachments.get("plan.json")
    if raw is None and "plan" in reader.metadata:
        raw = reader.metadata["plan"].get("json", "").encode()
    if raw is None:
        raise UavTwinError(f"{path}: no plan in this log (not written by 'uav-twin run'?)")
    try:
        return plan_from_dict(json.loads(raw), source=f"{path}: plan")
    except (json.JSONDecodeError, PlanError) as err:
        raise UavTwinError(f"{path}: the plan stored in the log is unreadable ({err})") from None


def _day_of(reader: LogReader, path: Path) -> DaySummary:
    """The summary the live run kept: its plan, the missions it flew (each vehicle's dialect) and its
    window, from the log's header."""
    plan = _plan_of(reader, path)
    run = reader.metadata.get("run", {})
    try:
        missions = [[item_from_dict(d) for d in m] for m in json.loads(run["missions"])]
        window = json.loads(run["window"]) if "window" in run else {}
    except (KeyError, TypeError, ValueError):
        return DaySummary(plan)  # a log from before the run began (cut short), or without missions
    return DaySummary(plan, missions, end_s=window.get("end_s"), first_hour=window.get("first_hour", 0))


def _open(p: Path) -> LogReader:
    """The reader of the MCAP file ``p`` (one line naming the problem when it is none)."""
    if not p.is_file():
        raise UavTwinError(f"{p}: log file not found (make one with 'uav-twin run --out FILE')")
    with open(p, "rb") as fh:
        magic = fh.read(8)
    if magic != _MCAP_MAGIC:
        raise UavTwinError(f"{p}: not an MCAP file")
    return LogReader(p)


def _route(topic: str, inputs: set[str]) -> tuple[int, str] | None:
    """Where a channel's messages go: (uav, message name) for the summary, (-1, "/events") for the
    event log, None for neither."""
    m = _TOPIC.match(topic)
    route = (int(m.group(1)), m.group(2)) if m and m.group(2) in inputs else None
    if (s := _SHADOW.match(topic)) is not None:
        route = (int(s.group(1)), "TWIN_BATTERY")
    if topic == "/events":
        route = (-1, "/events")
    return route


def _read(reader: LogReader, p: Path) -> tuple[DaySummary, dict[str, int], list[tuple[int, int, str]]]:
    """Every record of the log in file order: the summary fed (from the first record after the run's
    header), the count per topic and the events (t_ns, level, text)."""
    day: DaySummary | None = None
    feed_ids: dict[int, tuple[int, str] | None] = {}
    topics: dict[str, int] = {}
    events: list[tuple[int, int, str]] = []
    inputs = set(SUMMARY_INPUTS)
    loads = json.loads
    for cid, t_ns, data in reader.records():
        route = feed_ids.get(cid, ...)
        if route is ...:
            route = feed_ids[cid] = _route(reader.channels[cid][0], inputs)
        topic = reader.channels[cid][0]
        topics[topic] = topics.get(topic, 0) + 1
        if route is None:
            continue
        if route[0] < 0:
            d = loads(data)
            events.append((t_ns, d.get("level", 0), d.get("message", "")))
            continue
        if day is None:
            if "run" not in reader.metadata:
                continue  # the bring-up: the day's summary begins with its missions
            day = _day_of(reader, p)
        day.feed(route[0], t_ns, route[1], loads(data))
    return (day if day is not None else _day_of(reader, p)), topics, events


def _live_summary(reader: LogReader) -> Any:
    """The live run's summary from the log's metadata, None where it holds none (readable)."""
    if "summary" not in reader.metadata:
        return None
    try:
        return json.loads(reader.metadata["summary"]["json"])
    except (KeyError, json.JSONDecodeError):
        return None


def replay_log(path: str | Path) -> Replay:
    """Read ``path`` once and recompute the day's summary."""
    p = Path(path)
    reader = _open(p)
    day, topics, events = _read(reader, p)
    summary = day.result()
    summary["log"] = p.name
    live = _live_summary(reader)
    dev_check = None
    if isinstance(live, dict) and live.get("deviation"):
        dev_check = check_deviation(day.plan, day, live["deviation"])
        summary["deviation_check"] = dev_check.to_dict()
    return Replay(
        summary=summary,
        plan=day.plan,
        day=day,
        live_summary=live,
        truncated=reader.truncated if not reader.complete else None,
        messages=reader.messages,
        topics=topics,
        events=events,
        deviation_check=dev_check,
    )
