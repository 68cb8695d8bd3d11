"""Live monitoring of the flown day: every message logged, the summary fed, the vehicles watched."""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import pymap3d

from uav_twin.missions import gcs
from uav_twin.missions.deviation import DeviationWatch
from uav_twin.missions.items import COMMAND_NAMES, home_xy, level_of_alt
from uav_twin.missions.mcaplog import McapLog, scene_entity
from uav_twin.missions.plan import Plan
from uav_twin.missions.summary import (
    BATTERY_TOL_FRAC,
    LOG_INFO,
    LOG_WARN,
    SUMMARY_INPUTS,
    DaySummary,
)
from uav_twin.missions.uploads import UploadJobs
from uav_twin.twin import physics
from uav_twin.twin.errors import UavTwinError

RETRY_SCHEMA = {
    "title": "uavtwin.Retry",
    "description": "A protocol retry of the executor (a step resent after its timeout, an item re-requested)",
    "type": "object",
    "properties": {
        "uav": {"type": "integer"},
        "what": {"type": "string"},
        "retries": {"type": "integer", "description": "retries of this UAV's link so far"},
        "wall_s": {"type": "number", "description": "monotonic wall clock, s"},
    },
    "required": ["uav", "what", "retries"],
}

PX4_MODES = {
    (1, 0): "MANUAL",
    (2, 0): "ALTCTL",
    (3, 0): "POSCTL",
    (4, 1): "AUTO.READY",
    (4, 2): "AUTO.TAKEOFF",
    (4, 3): "AUTO.LOITER",
    (4, 4): "AUTO.MISSION",
    (4, 5): "AUTO.RTL",
    (4, 6): "AUTO.LAND",
    (4, 8): "AUTO.FOLLOW",
    (4, 9): "AUTO.PRECLAND",
    (5, 0): "ACRO",
    (6, 0): "OFFBOARD",
    (7, 0): "STABILIZED",
}


def px4_mode_name(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return PX4_MODES.get((main, sub)) or PX4_MODES.get((main, 0)) or f"mode {main}.{sub}"


class VehicleClocks:
    """Simulated time of each vehicle's messages.

    SYSTEM_TIME pairs the vehicle's UTC (``time_unix_usec``; the simulated UTC on the twin) with
    its ``time_boot_ms``; from it every message that carries ``time_boot_ms`` is stamped exactly,
    the others with the vehicle's latest time.  Before the first SYSTEM_TIME (uploads at 00:00,
    paused) the embedded fleet's clock, else the start of the day, stands in.
    """

    def __init__(self, epoch_ns: int, n: int, fleet_clock: Any = None):
        self.epoch_ns = epoch_ns
        self.fleet_clock = fleet_clock
        self.offset = [None] * n  # unix ns at time_boot_ms = 0
        self.last = [epoch_ns] * n

    def system_time(self, i: int, unix_usec: int, boot_ms: int) -> None:
        if unix_usec <= 0:
            return
        off = int(unix_usec) * 1000 - int(boot_ms) * 1_000_000
        off -= off % 1_000_000  # whole ms: the twin's time_boot_ms is truncated to the ms
        cur = self.offset[i]
        if cur is None or abs(off - cur) > 1_000_000_000:  # first, or the vehicle rebooted / jumped
            self.offset[i] = off

    def stamp(self, i: int, boot_ms: int | None) -> int:
        off = self.offset[i]
        if boot_ms is not None and off is not None:
            t = off + boot_ms * 1_000_000
            if t > self.last[i]:
                self.last[i] = t
            return t
        if off is None and self.fleet_clock is not None:
            t = self.epoch_ns + int(self.fleet_clock.now() * 1e9)
            if t > self.last[i]:
                self.last[i] = t
        elif off is None and boot_ms is not None:
            # no SYSTEM_TIME yet (attaching mid-day): the twin boots at 00:00, so boot time is time of day;
            # a real autopilot's guess is corrected by its first SYSTEM_TIME (the summary waits for it)
            return self.epoch_ns + boot_ms * 1_000_000
        return self.last[i]

    def now_ns(self) -> int:
        """The run's time: the slowest vehicle's latest time."""
        return min(self.last)


class Monitor:
    """Per-message work of the run: log, summary, live checks, Foxglove views."""

    def __init__(
        self, plan: Plan, missions, log: McapLog, clock: VehicleClocks, opts: Any, warnings: list[str]
    ):
        self.plan, self.missions, self.log, self.clock, self.opts = plan, missions, log, clock, opts
        self.warnings = warnings
        self.summary = DaySummary(plan, missions)
        s = plan.scenario
        self.origin = plan.origin
        self.N = plan.n_uavs
        self.rx = 0
        self.t_ns = clock.epoch_ns
        self.mode = [None] * self.N
        self.armed = [None] * self.N
        self.last_hb = [0.0] * self.N
        self.silent = [False] * self.N
        self.enu = [(*home_xy(s, i), 0.0) for i in range(self.N)]
        self.level = [physics.GROUND] * self.N
        self.batt = [math.nan] * self.N
        self.yaw = [0.0] * self.N
        self.next_loc = [0.0] * self.N
        self.next_scene = 0.0
        self.homes: dict[int, tuple[int, int]] = {}
        self.cov_r = s.radio.coverage_radius_m
        self._inputs = set(SUMMARY_INPUTS)
        self._enu_cache: dict[tuple[int, int], tuple[float, float]] = {}
        self._printed: set[tuple[str, str]] = set()
        self.current = [0] * self.N  # MISSION_CURRENT.seq
        self.quiet = opts.quiet
        # faults, silences, deviations
        self.fleet: Any = None  # the embedded twin (unplugs), or None
        self.links: list[gcs.Link] = []
        self.silences: list[dict[str, Any]] = []
        self._silent_at = [0.0] * self.N
        self._unplugs = sorted(opts.unplugs, key=lambda u: u[1])
        self.jobs = UploadJobs(self)
        self.deviations = DeviationWatch(self)

    def event(self, level: int, text: str, t_ns: int | None = None, kind: str = "") -> None:
        """Log an event; warnings also go to stderr, each (UAV, kind) once (the log holds them all)."""
        t = self.clock.now_ns() if t_ns is None else t_ns
        self.log.event(level, text, t)
        if level >= LOG_WARN:
            self.warnings.append(text)
            key = (text.split(":", 1)[0], kind) if kind else None
            if not self.quiet and (key is None or key not in self._printed):
                if key is not None:
                    self._printed.add(key)
                    text += " (further ones of this UAV: see /events)"
                self._print(f"warning: {text}")

    def _print(self, text: str) -> None:
        bar = getattr(self, "bar", None)
        if bar is not None:
            bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr)

    def on_message(self, lk: gcs.Link, mt: gcs.MsgType, d: dict[str, Any]) -> None:
        i = lk.index
        name = mt.name
        self.rx += 1
        clock = self.clock
        if name == "SYSTEM_TIME":
            clock.system_time(i, d["time_unix_usec"], d["time_boot_ms"])
        t_ns = clock.stamp(i, d.get("time_boot_ms"))
        self.log.mavlink_fast(i, mt, d, t_ns)
        if name in self._inputs:
            if clock.offset[i] is not None:  # the summary needs exact times
                for lvl, text in self.summary.feed(i, t_ns, name, d):
                    self.event(lvl, text, t_ns, kind=name)
            if name == "GLOBAL_POSITION_INT":
                self._position(i, d, t_ns)
            elif name == "MISSION_ITEM_REACHED":
                self._reached(i, d["seq"], t_ns)
            elif name == "NAMED_VALUE_FLOAT" and d["name"] == "BATT_WH":
                self.batt[i] = d["value"]
        elif name == "HEARTBEAT":
            if d["type"] == gcs.mavlink.MAV_TYPE_GCS:
                return
            self.last_hb[i] = time.monotonic()
            if self.silent[i]:
                self.silent[i] = False
                gone = self.last_hb[i] - self._silent_at[i] + self.opts.silent_s
                self.event(LOG_INFO, f"uav{i}: heartbeat back after {gone:.1f} s of silence", t_ns)
                self.silences.append(
                    {"uav": i, "silent_wall_s": round(gone, 2), "back_at_h": round(self.t_h(t_ns), 4)}
                )
                self.jobs.add(i, self.jobs.back(lk, self.silences[-1]))
            mode = px4_mode_name(d["custom_mode"])
            armed = bool(d["base_mode"] & gcs.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if mode != self.mode[i]:
                if self.mode[i] is not None:
                    self.log.event(LOG_INFO, f"uav{i}: mode {self.mode[i]} -> {mode}", t_ns)
                self.mode[i] = mode
            if armed != self.armed[i]:
                if self.armed[i] is not None:
                    self.log.event(LOG_INFO, f"uav{i}: {'armed' if armed else 'disarmed'}", t_ns)
                self.armed[i] = armed
        elif name == "ATTITUDE":
            self.yaw[i] = d["yaw"] or 0.0
        elif name == "HOME_POSITION":
            self.homes[i] = (d["latitude"], d["longitude"])
        elif name == "MISSION_CURRENT":
            self.current[i] = d["seq"]
        elif name == "STATUSTEXT":
            sev = d["severity"]
            text = d["text"]
            self.event(LOG_WARN if sev <= 4 else LOG_INFO, f"uav{i}: {text}", t_ns)
            self.deviations.battery_news(i, text)

    def _position(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        alt = d["relative_alt"] / 1000.0
        self.level[i] = level_of_alt(self.plan.scenario, alt)
        t = (t_ns - self.clock.epoch_ns) / 1e9
        if t < self.next_loc[i]:
            return
        self.next_loc[i] = t + self.opts.location_every_s
        lat, lon = d["lat"] / 1e7, d["lon"] / 1e7
        key = (d["lat"], d["lon"])
        en = self._enu_cache.get(key)
        if en is None:  # UAVs hover most of the day: the same lat/lon comes back again and again
            e, n, _ = pymap3d.geodetic2enu(lat, lon, self.origin[2], *self.origin)
            en = (float(e), float(n))
            if len(self._enu_cache) > 100_000:
                self._enu_cache.clear()
            self._enu_cache[key] = en
        self.enu[i] = (en[0], en[1], alt)
        self.log.location(i, lat, lon, d["alt"] / 1000.0, t_ns)
        half = self.yaw[i] / 2.0  # ENU yaw: heading (clockwise from north) -> counter-clockwise from east
        yaw_enu = math.pi / 2 - 2 * half
        self.log.transform(
            "site", f"uav{i}", self.enu[i], (0.0, 0.0, math.sin(yaw_enu / 2), math.cos(yaw_enu / 2)), t_ns
        )
        if t >= self.next_scene:
            self.next_scene = t + self.opts.scene_every_s
            ents = []
            for k in range(self.N):
                lv = self.level[k]
                name = physics.LEVEL_NAMES[lv] if lv >= 0 else "moving"
                b = self.batt[k]
                label = f"uav{k} {name}" + ("" if math.isnan(b) else f" {b:.0f} Wh")
                ents.append(scene_entity(k, self.enu[k], lv, self.cov_r, label, t_ns))
            self.log.scene(ents, t_ns)

    def _reached(self, i: int, seq: int, t_ns: int) -> None:
        items = self.missions[i]
        if 0 <= seq < len(items):
            it = items[seq]
            what = COMMAND_NAMES.get(it.command, str(it.command))
            act = physics.LEVEL_NAMES[it.action] if 0 <= it.action <= 2 else "?"
            self.log.event(LOG_INFO, f"uav{i}: reached item {seq} {what} (hour {it.hour}, {act})", t_ns)

    # ------------------------------------------------------------------ faults, silences, re-planning
    def t_h(self, t_ns: int) -> float:
        return (t_ns - self.clock.epoch_ns) / 3.6e12

    def on_retry(self, lk: gcs.Link, what: str) -> None:
        """A protocol retry on a link: logged (``/events`` and ``/executor/retries``), counted."""
        t_ns = self.clock.now_ns()
        self.log.event(LOG_INFO, f"uav{lk.index}: retry: {what}", t_ns)
        self.log.write(
            "/executor/retries",
            RETRY_SCHEMA,
            {"uav": lk.index, "what": what, "retries": lk.retries, "wall_s": round(time.monotonic(), 3)},
            t_ns,
        )

    def _run_unplugs(self, sim: float) -> None:
        while self._unplugs and sim >= self._unplugs[0][1]:
            i, _at, wall_s = self._unplugs.pop(0)
            if self.fleet is None or not hasattr(self.fleet, "unplug"):
                self.event(LOG_WARN, f"uav{i}: cannot unplug: no embedded twin", kind="unplug")
                continue
            self.fleet.unplug(i, wall_s)
            self.event(LOG_INFO, f"uav{i}: link unplugged for {wall_s:g} s of wall time (fault injection)")

    def check_fleet(self, gs: gcs.GroundStation) -> None:
        """The vehicles must be the plan's fleet: distinct systems, homes where the plan puts them."""
        ids = [lk.sysid for lk in gs.links]
        if len(set(ids)) != len(ids):
            raise UavTwinError(f"the vehicles are not {len(ids)} distinct systems (system ids {ids})")
        if len(self.homes) < self.N:  # streams may not flow yet (a paused twin): ask for it
            missing = [lk for lk in gs.links if lk.index not in self.homes]
            asks = [
                gcs.Command(
                    link=lk,
                    command=gcs.mavlink.MAV_CMD_REQUEST_MESSAGE,
                    params=(float(gcs.mavlink.MAVLINK_MSG_ID_HOME_POSITION),),
                    retries=2,
                )
                for lk in missing
            ]
            gs.run_all(asks, deadline_s=10.0)
        end = time.monotonic() + 2.0
        while len(self.homes) < self.N and time.monotonic() < end:
            gs.poll(0.05)
        for i in range(self.N):
            if i not in self.homes:
                self.event(LOG_WARN, f"uav{i}: no HOME_POSITION; cannot check that it is the plan's uav{i}")
        if self.opts.attach:
            return  # mid-day: the batteries are what the day made of them
        # the battery the plan starts from (vehicles that publish BATT_WH: the twin)
        asks = [
            gcs.Command(
                link=lk,
                command=gcs.mavlink.MAV_CMD_REQUEST_MESSAGE,
                params=(float(gcs.mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT),),
                retries=1,
            )
            for lk in gs.links
            if math.isnan(self.batt[lk.index])
        ]
        if asks:
            gs.run_all(asks, deadline_s=5.0)
            end = time.monotonic() + 0.3
            while time.monotonic() < end:
                gs.poll(0.05)
        s_bat = self.plan.scenario.battery
        for i, b in enumerate(self.batt):
            if not math.isnan(b) and abs(b - s_bat.initial_wh) > BATTERY_TOL_FRAC * s_bat.capacity_wh:
                raise UavTwinError(
                    f"the plan's scenario does not fit the vehicles: vehicle {i} starts with {b:.1f} Wh, "
                    f"the plan with battery.initial_wh = {s_bat.initial_wh:g} Wh"
                )
        from uav_twin.missions.items import latlon_e7_to_enu

        s = self.plan.scenario
        for i, (lat, lon) in sorted(self.homes.items()):
            e, n = latlon_e7_to_enu(lat, lon, self.origin)
            hx, hy = home_xy(s, i)
            if math.hypot(e - hx, n - hy) > 25.0:
                raise UavTwinError(
                    f"the plan's fleet does not fit the vehicles: vehicle {i} is at home "
                    f"{e:.0f} m E {n:.0f} m N of "
                    f"the plan's origin, the plan puts uav{i} at {hx:.0f} m E {hy:.0f} m N"
                )

    def fly(self, gs: gcs.GroundStation, end_s: float) -> str | None:
        """Poll until every vehicle's time passed the end of the plan (and its end samples came).

        Returns None, or the reason (``opts.stop_event.reason``, e.g. "SIGTERM") when stopped early."""
        stop = self.opts.stop_event
        stopped: str | None = None
        bar = None
        if self.opts.progress and not self.quiet and sys.stderr.isatty():
            try:
                from tqdm import tqdm

                bar = tqdm(
                    total=round(end_s / 3600.0, 2),
                    unit="h",
                    desc="simulated day",
                    file=sys.stderr,
                    bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.0f} h "
                    "[{elapsed}<{remaining}]",
                    leave=False,
                )
            except Exception:
                bar = None
        self.bar = bar
        self.links = gs.links
        now = time.monotonic()
        for i in range(self.N):
            self.last_hb[i] = self.last_hb[i] or now
        last_bar = 0.0
        end_wall = None
        all_quiet_since = None
        last_seen: list[int] = []
        # a lossy link may lose the sample at the very end: then let the twin run a few samples past it
        end_margin = 1.0 if self.opts.link_faults is None else 60.0
        progress_wall = time.monotonic()
        end_ns = self.clock.epoch_ns + int(end_s * 1e9)
        try:
            fc = self.clock.fleet_clock
            pace = fc is not None and getattr(fc, "is_max", False) and hasattr(fc, "set_limit")
            lead = self.opts.max_lead_s
            while True:
                if stop is not None and stop.is_set():
                    stopped = getattr(stop, "reason", "") or "stop"
                    self.event(
                        LOG_WARN,
                        f"day stopped at {self.clock.now_ns() / 3.6e12 % 24:.2f} h ({stopped})",
                        kind="stop",
                    )
                    break
                n = gs.poll(0.02)
                now = time.monotonic()
                if self.jobs:
                    self.jobs.run(gs)
                # the day's time: the slowest vehicle that still talks (a silent one must not hold the
                # others: it is reported, and picked up again when it comes back)
                live = [t for t, quiet in zip(self.clock.last, self.silent, strict=True) if not quiet]
                sim = ((min(live) if live else self.clock.now_ns()) - self.clock.epoch_ns) / 1e9
                self._run_unplugs(sim)
                self.deviations.check_hours(sim)
                if pace:
                    # backpressure for the embedded twin at speed max: it may run at most `lead`
                    # simulated seconds ahead of what we logged (UDP would drop what we can't read)
                    # (in 10 s steps, so a twin in another process gets a line per 10 s; never past the
                    # end of the day: the log holds the day and its end samples, nothing after)
                    fc.set_limit(min(math.floor((sim + lead) / 10.0) * 10.0, end_s + end_margin))
                for i in range(self.N):
                    if not self.silent[i] and now - self.last_hb[i] > self.opts.silent_s:
                        self.silent[i] = True
                        self._silent_at[i] = now
                        self.event(LOG_WARN, f"uav{i}: silent for {self.opts.silent_s:g} s (no HEARTBEAT)")
                if n == 0:
                    all_quiet_since = all_quiet_since or now
                    if now - all_quiet_since > max(120.0, 10 * self.opts.silent_s):
                        raise gcs.LinkError(
                            f"every vehicle stopped answering at {sim / 3600:.2f} h of the day"
                        )
                else:
                    all_quiet_since = None
                if bar is not None and now - last_bar > 0.2:
                    last_bar = now
                    bar.n = round(min(sim, end_s) / 3600.0, 2)
                    bar.refresh()
                if all(
                    self.silent[i]
                    or (
                        self.clock.last[i] >= end_ns
                        and (not self.summary.batt[i].t or self.summary.batt[i].t[-1] >= end_s)
                    )
                    for i in range(self.N)
                ) and not all(self.silent):
                    for i in range(self.N):
                        if self.silent[i]:
                            self.event(LOG_WARN, f"uav{i}: still silent at the end of the day", kind="end")
                    break
                if sim >= end_s:
                    end_wall = end_wall or now
                    if now - end_wall > self.opts.end_grace_s:
                        break
                # held at the end of the day (speed max) with a vehicle's last samples lost on the way
                # (a lossy link): nothing more will come
                if self.clock.last != last_seen:
                    last_seen, progress_wall = list(self.clock.last), now
                elif pace and sim + lead >= end_s and now - progress_wall > self.opts.end_grace_s + 1.0:
                    late = [i for i in range(self.N) if self.clock.last[i] < end_ns]
                    self.event(
                        LOG_WARN,
                        "end of the day: the last samples of "
                        + ", ".join(f"uav{i}" for i in late)
                        + " were lost on the way",
                        kind="end",
                    )
                    break
        finally:
            if bar is not None:
                bar.close()
            self.bar = None
        t = self.clock.now_ns()
        if stopped:
            return stopped
        for i, items in enumerate(self.missions):
            missed = [k for k in range(len(items)) if k not in self.summary.reached[i]]
            if missed and not self.opts.attach:
                self.event(
                    LOG_WARN, f"uav{i}: {len(missed)} mission item(s) never reached (first: {missed[0]})", t
                )
        self.event(LOG_INFO, "end of the planned day", t)
        return None
