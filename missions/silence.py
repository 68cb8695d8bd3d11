"""Vehicles that go silent: no HEARTBEAT for ``silent_s`` wall seconds is reported, and a vehicle back
from a silence is asked whether it still holds its mission (:meth:`missions.uploads.UploadJobs.back`)."""

from __future__ import annotations

from typing import Any

from uav_twin.missions.clocks import VehicleClocks
from uav_twin.missions.events import RunEvents
from uav_twin.missions.summary import LOG_INFO, LOG_WARN
from uav_twin.missions.tracking import VehicleState
from uav_twin.missions.uploads import UploadJobs


class SilenceWatch:
    """Which vehicles are silent now, and the silences of the day (``silences``: the summary's)."""

    def __init__(
        self,
        states: list[VehicleState],
        clock: VehicleClocks,
        events: RunEvents,
        jobs: UploadJobs,
        silent_s: float,
    ):
        self.states, self.clock, self.events, self.jobs = states, clock, events, jobs
        self.silent_s = silent_s
        n = len(states)
        self.silent = [False] * n
        self._since = [0.0] * n  # wall s (monotonic) it was found silent
        self.silences: list[dict[str, Any]] = []

    def never_answered(self, i: int) -> None:
        """Vehicle ``i`` sent no first HEARTBEAT: silent from the start (the day's clock follows the rest)."""
        self.silent[i] = True

    def heartbeat(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        """A silent vehicle's HEARTBEAT: it is back (logged, recorded, its mission checked)."""
        if not self.silent[i]:
            return
        self.silent[i] = False
        gone = self.states[i].last_heartbeat - self._since[i] + self.silent_s
        self.events.event(LOG_INFO, f"uav{i}: heartbeat back after {gone:.1f} s of silence", t_ns)
        t_h = (t_ns - self.clock.epoch_ns) / 3.6e12
        self.silences.append({"uav": i, "silent_wall_s": round(gone, 2), "back_at_h": round(t_h, 4)})
        self.jobs.add(i, self.jobs.back(i, self.silences[-1]))

    def check(self, now: float) -> None:
        """Report each vehicle whose latest HEARTBEAT is more than ``silent_s`` before ``now`` (wall s)."""
        for i, st in enumerate(self.states):
            if not self.silent[i] and now - st.last_heartbeat > self.silent_s:
                self.silent[i] = True
                self._since[i] = now
                self.events.event(LOG_WARN, f"uav{i}: silent for {self.silent_s:g} s (no HEARTBEAT)")

    @property
    def all_silent(self) -> bool:
        return all(self.silent)
