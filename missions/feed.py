"""The day's summary fed live: every message the summary reads (:data:`SUMMARY_INPUTS`, and the energy
shadow's ``TWIN_BATTERY``) goes to :meth:`DaySummary.feed` once its vehicle's time base is known, its
findings become events; each mission item reached is logged as the item of the day it is."""

from __future__ import annotations

import functools
from typing import Any

from uav_twin.missions.clocks import VehicleClocks
from uav_twin.missions.events import RunEvents
from uav_twin.missions.items import COMMAND_NAMES
from uav_twin.missions.routing import Table
from uav_twin.missions.summary import SUMMARY_INPUTS, DaySummary
from uav_twin.twin.model import physics


class SummaryFeed:
    """Feeds ``summary`` with what the vehicles send, at their plan time."""

    def __init__(self, summary: DaySummary, clock: VehicleClocks, events: RunEvents):
        self.summary, self.clock, self.events = summary, clock, events
        self._reported_seq = [-1] * summary.N  # the last MISSION_ITEM_REACHED logged, per UAV

    def feed(self, name: str, i: int, d: dict[str, Any], t_ns: int) -> None:
        """Message ``name`` of vehicle ``i`` to the summary (it needs exact times: once the vehicle's
        time base is known); what it finds (deviations, late items) is logged."""
        if self.clock.based(i):
            for lvl, text in self.summary.feed(i, t_ns, name, d):
                self.events.event(lvl, text, t_ns, kind=name)

    def reached(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        """Log a MISSION_ITEM_REACHED as the item of the day it is (the vehicle's seq counts in the
        mission it holds now, which after a re-plan starts later in the day)."""
        seq = d["seq"]
        if self._reported_seq[i] == seq:
            return  # PX4 repeats the last MISSION_ITEM_REACHED about once a second
        self._reported_seq[i] = seq
        items = self.summary.missions[i]
        k = seq + self.summary.seq_offset[i]
        if 0 <= k < len(items):
            it = items[k]
            what = COMMAND_NAMES.get(it.command, str(it.command))
            act = physics.LEVEL_NAMES[it.action] if 0 <= it.action <= 2 else "?"
            self.events.note(f"uav{i}: reached item {k} of the day, {what} (hour {it.hour}, {act})", t_ns)

    def table(self) -> Table:
        """One feeding handler per message the summary reads."""
        return {name: [functools.partial(self.feed, name)] for name in SUMMARY_INPUTS}
