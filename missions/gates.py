"""Hour gates: a wait still under way once its hour has begun on the vehicle's own clock is ended
(MISSION_SET_CURRENT to the next item), for dialects whose waits count planned seconds (the moves before
them may have taken longer than planned)."""

from __future__ import annotations

import time
from typing import Any

from uav_twin.missions import gcs
from uav_twin.missions.clocks import VehicleClocks
from uav_twin.missions.events import RunEvents
from uav_twin.missions.items import WAIT
from uav_twin.missions.silence import SilenceWatch
from uav_twin.missions.summary import DaySummary
from uav_twin.missions.tracking import VehicleState

GATE_TOL_S = 1.0  # a wait still under way this long (sim s) after its hour began is ended
GATE_RETRY_S = 2.0  # wall s before a MISSION_SET_CURRENT that changed nothing is sent again
_NEVER = 1 << 62


class HourGate:
    """Ends waits whose hour has begun; until a vehicle's clock passes the earliest such hour (or a
    current item changes), :meth:`check` has nothing to do."""

    def __init__(
        self,
        summary: DaySummary,
        clock: VehicleClocks,
        states: list[VehicleState],
        silence: SilenceWatch,
        events: RunEvents,
    ):
        self.summary, self.clock, self.states, self.silence, self.events = (
            summary,
            clock,
            states,
            silence,
            events,
        )
        self._sent: dict[int, tuple[int, float]] = {}  # uav -> (wait seq ended, wall s sent)
        self._next_ns = 0  # no wait can need ending before any vehicle's clock passes this

    def current(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        """MISSION_CURRENT (before the vehicle's state takes it): a new current item may be a wait."""
        if d["seq"] != self.states[i].current:
            self._next_ns = 0

    def check(self, links: list[gcs.Link]) -> None:
        """Send MISSION_SET_CURRENT past every wait whose hour has begun (again after
        :data:`GATE_RETRY_S` while it changed nothing)."""
        if max(self.clock.last) < self._next_ns:
            return
        now = time.monotonic()
        nxt = _NEVER
        for i, lk in enumerate(links):
            due = self._due(i)
            if due is None:
                continue
            if self.clock.last[i] < due:  # its hour is still to come
                nxt = min(nxt, due)
                continue
            nxt = 0  # look again until MISSION_CURRENT says it moved on
            self._end_wait(i, lk, now)
        self._next_ns = nxt

    def _due(self, i: int) -> int | None:
        """Plan time (ns) vehicle ``i``'s current wait is to be ended at; None: no wait to watch."""
        st = self.states[i]
        d = st.dialect
        if d is None or not d.gate_hours or self.silence.silent[i]:
            return None
        items = self.summary.missions[i]
        k = st.current + self.summary.seq_offset[i]
        if not 0 <= k < len(items) - 1 or items[k].kind != WAIT:
            return None
        return self.clock.epoch_ns + int((items[k].expect_s + GATE_TOL_S) * 1e9)

    def _end_wait(self, i: int, lk: gcs.Link, now: float) -> None:
        seq = self.states[i].current
        sent = self._sent.get(i)
        if sent is not None and sent[0] == seq and now - sent[1] < GATE_RETRY_S:
            return  # asked already
        lk.send(gcs.mavlink.MAVLink_mission_set_current_message(lk.sysid, lk.compid, seq + 1))
        if sent is not None and sent[0] == seq:
            lk.retried(f"hour gate: MISSION_SET_CURRENT {seq + 1} repeated")
        self._sent[i] = (seq, now)
        it = self.summary.missions[i][seq + self.summary.seq_offset[i]]
        self.events.note(
            f"uav{i}: {it.hour:02d}:00 began during its wait (item {seq}): on to item {seq + 1}",
            self.clock.last[i],
        )
