"""The flown day's loop: poll every link until every vehicle's time has passed the end of the window
(and its end samples came), while the per-link jobs, the scheduled unplugs, the deviation watch, the
hour gates, the embedded twin's pacing and the silence watch get their turn."""

from __future__ import annotations

import math
import sys
import time
from typing import TYPE_CHECKING, Any

from uav_twin.missions import gcs
from uav_twin.missions.config import Unplug
from uav_twin.missions.items import HOME
from uav_twin.missions.summary import LOG_INFO, LOG_WARN

if TYPE_CHECKING:
    from uav_twin.missions.config import RunConfig, StopRequest
    from uav_twin.missions.events import RunEvents
    from uav_twin.missions.vehicles import Vehicles
    from uav_twin.missions.watch import DayWatch, Watch

PACE_STEP_S = 10.0  # sim s: the twin's limit moves in these steps (a line per step to a child process)
ALL_QUIET_S = 120.0  # wall s of no message at all (at least 10 silences) before the day is given up


class Unplugs:
    """The scheduled unplugs of the embedded twin's links, each done once the day's time reaches it."""

    def __init__(self, unplugs: tuple[Unplug, ...], vehicles: Vehicles, events: RunEvents):
        self._todo = sorted(unplugs, key=lambda u: u.at_s)
        self.vehicles, self.events = vehicles, events

    def run(self, sim_s: float) -> None:
        """Do every unplug due at simulated ``sim_s``."""
        while self._todo and sim_s >= self._todo[0].at_s:
            u = self._todo.pop(0)
            if not self.vehicles.unplug(u.uav, u.wall_s):
                self.events.event(LOG_WARN, f"uav{u.uav}: cannot unplug: no embedded twin", kind="unplug")
                continue
            self.events.event(
                LOG_INFO, f"uav{u.uav}: link unplugged for {u.wall_s:g} s of wall time (fault injection)"
            )


def progress_bar(cfg: RunConfig, end_s: float) -> Any:
    """A tqdm bar of the simulated day on a terminal (not quiet, progress asked for), else None."""
    if not cfg.output.progress or cfg.output.quiet or not sys.stderr.isatty():
        return None
    try:
        from tqdm import tqdm

        return tqdm(
            total=round(end_s / 3600.0, 2),
            unit="h",
            desc="simulated day",
            file=sys.stderr,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.0f} h [{elapsed}<{remaining}]",
            leave=False,
        )
    except Exception:
        return None


class DayLoop:
    """One flown day (to simulated ``end_s``) of the run watched by ``w`` and ``day``."""

    def __init__(
        self,
        gs: gcs.GroundStation,
        w: Watch,
        day: DayWatch,
        cfg: RunConfig,
        end_s: float,
        unplugs: Unplugs,
        stop: StopRequest | None,
    ):
        self.gs, self.w, self.day, self.cfg, self.end_s = gs, w, day, cfg, end_s
        self.unplugs, self.stop = unplugs, stop
        self.clock = w.clock
        self.end_ns = self.clock.epoch_ns + int(end_s * 1e9)
        fc = w.vehicles.clock
        self.fleet_clock = fc
        self.pace = fc is not None and fc.is_max
        self.lead = cfg.twin.max_lead_s
        # a lossy link may lose the sample at the very end: then let the twin run a few samples past it
        self.end_margin = 1.0 if cfg.faults.link is None else 60.0
        self.bar: Any = None
        self._last_bar = 0.0
        self._end_wall: float | None = None
        self._all_quiet_since: float | None = None
        self._last_seen: list[int] = []
        self._progress_wall = time.monotonic()

    def fly(self) -> str | None:
        """Poll until the day is over.  Returns None, or the stop request's reason (e.g. "SIGTERM")."""
        self.w.tracker.heard_from(time.monotonic())
        self.bar = progress_bar(self.cfg, self.end_s)
        try:
            with self.w.events.printing_through(self.bar):
                stopped = self._loop()
        finally:
            if self.bar is not None:
                self.bar.close()
        if stopped:
            return stopped
        self._report_missed(self.clock.now_ns())
        return None

    def _loop(self) -> str | None:
        while True:
            if self.stop is not None and self.stop.is_set():
                reason = self.stop.reason or "stop"
                day_h = (self.clock.now_ns() - self.clock.epoch_ns) / 3.6e12  # the plan's (the site's) hour
                self.w.events.event(LOG_WARN, f"day stopped at {day_h:.2f} h ({reason})", kind="stop")
                return reason
            n = self.gs.poll(0.02)
            now = time.monotonic()
            sim = self._step(now)
            self._check_alive(n, now, sim)
            if self.bar is not None and now - self._last_bar > 0.2:
                self._last_bar = now
                self.bar.n = round(min(sim, self.end_s) / 3600.0, 2)
                self.bar.refresh()
            if self._done(sim, now):
                return None

    def _step(self, now: float) -> float:
        """Everything that runs beside the polls (``now``: wall s); returns the day's time (sim s)."""
        w = self.w
        if w.jobs:
            w.jobs.run(self.gs)
        sim = self._day_s()
        self.unplugs.run(sim)
        self.day.deviation.check_hours(sim)
        self.day.gate.check(self.gs.links)
        if self.pace:
            # backpressure for the embedded twin at speed max: it may run at most `lead` simulated
            # seconds ahead of what was logged (UDP would drop what is not read), in steps, never past
            # the end of the day (the log holds the day and its end samples, nothing after)
            step = math.floor((sim + self.lead) / PACE_STEP_S) * PACE_STEP_S
            self.fleet_clock.set_limit(min(step, self.end_s + self.end_margin))
        w.silence.check(now)
        return sim

    def _day_s(self) -> float:
        """The day's time: the slowest vehicle that still talks (a silent one must not hold the others:
        it is reported, and picked up again when it comes back), sim s since 00:00."""
        live = [t for t, quiet in zip(self.clock.last, self.w.silence.silent, strict=True) if not quiet]
        return ((min(live) if live else self.clock.now_ns()) - self.clock.epoch_ns) / 1e9

    def _check_alive(self, n: int, now: float, sim: float) -> None:
        """A link failure when no vehicle has sent anything for long."""
        if n:
            self._all_quiet_since = None
            return
        self._all_quiet_since = self._all_quiet_since or now
        if now - self._all_quiet_since > max(ALL_QUIET_S, 10 * self.cfg.link.silent_s):
            raise gcs.LinkError(f"every vehicle stopped answering at {sim / 3600:.2f} h of the day")

    def _done(self, sim: float, now: float) -> bool:
        """Is the day over: every vehicle past its end (or silent), the grace after the end spent, or
        (held at the end, speed max) a vehicle's last samples lost on the way?"""
        silent = self.w.silence.silent
        if self._all_past_end() and not all(silent):
            for i, quiet in enumerate(silent):
                if quiet:
                    self.w.events.event(LOG_WARN, f"uav{i}: still silent at the end of the day", kind="end")
            return True
        if sim >= self.end_s:
            self._end_wall = self._end_wall or now
            if now - self._end_wall > self.cfg.output.end_grace_s:
                return True
        if self.clock.last != self._last_seen:
            self._last_seen, self._progress_wall = list(self.clock.last), now
        elif (
            self.pace
            and sim + self.lead >= self.end_s
            and now - self._progress_wall > self.cfg.output.end_grace_s + 1.0
        ):
            late = [i for i, t in enumerate(self.clock.last) if t < self.end_ns]
            self.w.events.event(
                LOG_WARN,
                "end of the day: the last samples of "
                + ", ".join(f"uav{i}" for i in late)
                + " were lost on the way",
                kind="end",
            )
            return True
        return False

    def _all_past_end(self) -> bool:
        batt = self.day.summary.batt
        return all(
            quiet or (t >= self.end_ns and (not batt[i].t or batt[i].t[-1] >= self.end_s))
            for i, (t, quiet) in enumerate(zip(self.clock.last, self.w.silence.silent, strict=True))
        )

    def _report_missed(self, t_ns: int) -> None:
        """Each vehicle's items due in the window and never reached; the end of the day."""
        day = self.day.summary
        for i, items in enumerate(day.missions):
            due = [k for k, it in enumerate(items) if it.kind != HOME and it.expect_s <= day.end_s]
            missed = [k for k in due if k not in day.reached[i]]
            if missed and not self.cfg.attach:
                self.w.events.event(
                    LOG_WARN,
                    f"uav{i}: {len(missed)} mission item(s) never reached (first: {missed[0]})",
                    t_ns,
                )
        self.w.events.event(LOG_INFO, "end of the planned day", t_ns)
