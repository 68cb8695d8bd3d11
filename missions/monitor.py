"""Live monitoring of the flown day: every message logged, the summary fed, the vehicles watched."""

from __future__ import annotations

import math
import sys
import time
from typing import TYPE_CHECKING, Any

import pymap3d

from uav_twin.missions import gcs
from uav_twin.missions.clocks import VehicleClocks
from uav_twin.missions.config import RunConfig, StopRequest
from uav_twin.missions.deviation import DeviationWatch
from uav_twin.missions.dialects import DIALECTS, Dialect
from uav_twin.missions.items import COMMAND_NAMES, HOME, WAIT, MissionItem, home_xy, level_of_alt
from uav_twin.missions.mcaplog import McapLog, scene_entity
from uav_twin.missions.plan import Plan
from uav_twin.missions.shadow import EnergyShadow
from uav_twin.missions.summary import (
    BATTERY_TOL_FRAC,
    LOG_INFO,
    LOG_WARN,
    SHADOW_TOPIC,
    SUMMARY_INPUTS,
    DaySummary,
)
from uav_twin.missions.uploads import UploadJobs
from uav_twin.missions.vehicles import Vehicles
from uav_twin.twin.model import physics
from uav_twin.twin.model.errors import UavTwinError

if TYPE_CHECKING:
    from uav_twin.twin.model.forecast import Replanner

GATE_TOL_S = 1.0  # a wait still under way this long (sim s) after its hour began is ended
_NEVER = 1 << 62
GATE_RETRY_S = 2.0  # wall s before a MISSION_SET_CURRENT that changed nothing is sent again
SHADOW_SCHEMA = {
    "title": "uavtwin.ShadowBattery",
    "description": "The executor's energy shadow: twin.model.physics over this vehicle's flown motion",
    "type": "object",
    "properties": {
        "battery_wh": {"type": "number", "description": "battery the plan's model gives, Wh"},
        "harvest_wh": {"type": "number", "description": "solar energy stored since the window began, Wh"},
        "used_wh": {"type": "number", "description": "energy used since the window began, Wh"},
        "power_w": {"type": "number", "description": "power drawn now, W"},
    },
    "required": ["battery_wh", "harvest_wh", "used_wh"],
}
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


class Monitor:
    """Per-message work of the run: log, summary, live checks, Foxglove views."""

    def __init__(
        self,
        plan: Plan,
        log: McapLog,
        clock: VehicleClocks,
        cfg: RunConfig,
        warnings: list[str],
        vehicles: Vehicles,
        start_wh: tuple[float, ...],
        stop: StopRequest | None = None,
        replanner: Replanner | None = None,
    ):
        self.plan, self.log, self.clock, self.cfg = plan, log, clock, cfg
        self.stop, self.replanner = stop, replanner
        self.warnings = warnings
        self.missions: list[list[MissionItem]] = []  # set by :meth:`begin`
        self.summary: DaySummary | None = None
        s = plan.scenario
        self.origin = plan.origin
        self.N = plan.n_uavs
        self.rx = 0
        self.t_ns = clock.epoch_ns
        self.mode = [None] * self.N
        self.armed = [None] * self.N
        self.landed: list[int | None] = [None] * self.N  # EXTENDED_SYS_STATE.landed_state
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
        self.quiet = cfg.output.quiet
        # faults, silences, deviations
        self.fleet = vehicles  # the run's vehicles (the embedded twin: unplugs, pacing)
        self.failed: dict[int, str] = {}  # vehicles left out of the day (link or vehicle failure): why
        self.start_wh = start_wh  # [N] Wh the vehicles start with (a window: then)
        self.links: list[gcs.Link] = []
        self.silences: list[dict[str, Any]] = []
        self._silent_at = [0.0] * self.N
        self._unplugs = sorted(cfg.faults.unplugs, key=lambda u: u[1])
        self.jobs = UploadJobs(self)
        self.deviations: DeviationWatch | None = None
        # the vehicles as they are: autopilot dialect, readiness, energy shadow, hour gates
        self.dialects: list[Dialect | None] = [None] * self.N
        self.state: list[dict[str, Any]] = [{} for _ in range(self.N)]
        self.shadows: list[EnergyShadow | None] = [None] * self.N
        self._gated: dict[int, tuple[int, float]] = {}  # uav -> (wait seq ended, wall s sent)
        self._next_gate_ns = 0  # no wait can need ending before any vehicle's clock passes this
        self._reported_seq = [-1] * self.N  # the last MISSION_ITEM_REACHED logged, per UAV
        self.wants_shadow = [False] * self.N  # reports no battery energy: the shadow stands in
        self.params: list[list[tuple[str, float, float]]] = [[] for _ in range(self.N)]  # set, read back

    def begin(self, missions: list[list[MissionItem]], end_s: float) -> None:
        """The day's missions are known (made for each vehicle's dialect): the summary starts."""
        self.missions = missions
        self.summary = DaySummary(self.plan, missions, end_s=end_s)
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
            if clock.based(i) and self.summary is not None:  # the summary needs exact times
                for lvl, text in self.summary.feed(i, t_ns, name, d):
                    self.event(lvl, text, t_ns, kind=name)
            if name == "GLOBAL_POSITION_INT":
                self._position(i, d, t_ns)
                if self.shadows[i] is not None:
                    self._shadow(i, d, t_ns)
            elif name == "EXTENDED_SYS_STATE":
                self.landed[i] = d["landed_state"]
            elif name == "MISSION_ITEM_REACHED":
                self._reached(i, d["seq"], t_ns)
            elif name == "MISSION_CURRENT":
                if d["seq"] != self.current[i]:
                    self._next_gate_ns = 0  # a new current item: a wait to watch, perhaps
                self.current[i] = d["seq"]
            elif name == "NAMED_VALUE_FLOAT" and d["name"] == "BATT_WH":
                self.batt[i] = d["value"]
            elif name == "NAMED_VALUE_FLOAT" and d["name"] == "BATT_CAP" and self.deviations is not None:
                self.deviations.capacity(i, d["value"], (t_ns - clock.epoch_ns) / 1e9)
            elif name == "BATTERY_STATUS" and self.deviations is not None:
                self.deviations.battery_state(i, d["charge_state"], (t_ns - clock.epoch_ns) / 1e9)
        elif name == "HEARTBEAT":
            if d["type"] == gcs.mavlink.MAV_TYPE_GCS:
                return
            self.last_hb[i] = time.monotonic()
            if self.silent[i]:
                self.silent[i] = False
                gone = self.last_hb[i] - self._silent_at[i] + self.cfg.link.silent_s
                self.event(LOG_INFO, f"uav{i}: heartbeat back after {gone:.1f} s of silence", t_ns)
                self.silences.append(
                    {"uav": i, "silent_wall_s": round(gone, 2), "back_at_h": round(self.t_h(t_ns), 4)}
                )
                self.jobs.add(i, self.jobs.back(lk, self.silences[-1]))
            self.state[i]["system_status"] = d["system_status"]
            if self.dialects[i] is None and d["autopilot"] in DIALECTS:
                self.dialects[i] = DIALECTS[d["autopilot"]]
                self.clock.set_mode(i, self.dialects[i].clock)
            dia = self.dialects[i]
            mode = dia.mode_name(d["custom_mode"]) if dia is not None else f"mode {d['custom_mode']}"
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
            self.state[i]["home"] = True
        elif name == "GPS_RAW_INT":
            self.state[i]["fix"] = d["fix_type"]
        elif name == "EKF_STATUS_REPORT":
            self.state[i]["ekf_flags"] = d["flags"]
        elif name == "STATUSTEXT":
            sev = d["severity"]
            text = d["text"]
            self.event(LOG_WARN if sev <= 4 else LOG_INFO, f"uav{i}: {text}", t_ns)

    def _position(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        alt = d["relative_alt"] / 1000.0
        self.level[i] = level_of_alt(self.plan.scenario, alt)
        t = (t_ns - self.clock.epoch_ns) / 1e9
        if t < self.next_loc[i]:
            return
        self.next_loc[i] = t + self.cfg.output.location_every_s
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
            self.next_scene = t + self.cfg.output.scene_every_s
            ents = []
            for k in range(self.N):
                lv = self.level[k]
                name = physics.LEVEL_NAMES[lv] if lv >= 0 else "moving"
                b = self.batt[k]
                label = f"uav{k} {name}" + ("" if math.isnan(b) else f" {b:.0f} Wh")
                ents.append(scene_entity(k, self.enu[k], lv, self.cov_r, label, t_ns))
            self.log.scene(ents, t_ns)

    def _reached(self, i: int, seq: int, t_ns: int) -> None:
        """Log a MISSION_ITEM_REACHED as the item of the day it is (the vehicle's seq counts in the
        mission it holds now, which after a re-plan starts later in the day)."""
        if self.summary is None or self._reported_seq[i] == seq:
            return  # PX4 repeats the last MISSION_ITEM_REACHED about once a second
        self._reported_seq[i] = seq
        items = self.summary.missions[i]
        k = seq + self.summary.seq_offset[i]
        if 0 <= k < len(items):
            it = items[k]
            what = COMMAND_NAMES.get(it.command, str(it.command))
            act = physics.LEVEL_NAMES[it.action] if 0 <= it.action <= 2 else "?"
            self.log.event(
                LOG_INFO, f"uav{i}: reached item {k} of the day, {what} (hour {it.hour}, {act})", t_ns
            )

    def _shadow(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        """Advance vehicle ``i``'s energy shadow with this GLOBAL_POSITION_INT; log and summarise it."""
        sh = self.shadows[i]
        assert sh is not None
        t = (t_ns - self.clock.epoch_ns) / 1e9
        vz_up = -d["vz"] / 100.0  # NED cm/s -> m/s up
        vh = math.hypot(d["vx"], d["vy"]) / 100.0
        landed = self.landed[i]
        known = landed not in (None, gcs.mavlink.MAV_LANDED_STATE_UNDEFINED)  # else: by the altitude
        down = landed == gcs.mavlink.MAV_LANDED_STATE_ON_GROUND or self.armed[i] is False
        on_ground = down if known else None
        times = sh.sample(t, d["relative_alt"] / 1000.0, vz_up, vh, on_ground)
        for k, ts in enumerate(times):
            b, h, u = sh.start if k < len(times) - 1 else (sh.battery_wh, sh.harvest_wh, sh.used_wh)
            rec = {
                "battery_wh": round(b, 4),
                "harvest_wh": round(h, 4),
                "used_wh": round(u, 4),
                "power_w": round(sh.power_w, 3),
            }
            ts_ns = self.clock.epoch_ns + round(ts * 1e9)
            self.log.write(f"/uav{i}/{SHADOW_TOPIC}", SHADOW_SCHEMA, rec, ts_ns)
            if self.summary is not None and self.clock.based(i):
                for lvl, text in self.summary.feed(i, ts_ns, "TWIN_BATTERY", rec):
                    self.event(lvl, text, ts_ns, kind="TWIN_BATTERY")
        self.batt[i] = sh.battery_wh

    def gate_hours(self, gs: gcs.GroundStation) -> None:
        """End a wait still under way once its hour has begun on the vehicle's own clock (dialects whose
        waits count planned seconds: the moves before them may have taken longer than planned).  Until
        a vehicle's clock passes the earliest such hour (or a current item changes), nothing to do."""
        if self.summary is None or max(self.clock.last) < self._next_gate_ns:
            return
        now = time.monotonic()
        nxt = _NEVER
        for i, lk in enumerate(gs.links):
            d = self.dialects[i]
            if d is None or not d.gate_hours or self.silent[i]:
                continue
            seq = self.current[i]
            items = self.summary.missions[i]
            k = seq + self.summary.seq_offset[i]
            if not 0 <= k < len(items) - 1 or items[k].kind != WAIT:
                continue
            due = self.clock.epoch_ns + int((items[k].expect_s + GATE_TOL_S) * 1e9)
            if self.clock.last[i] < due:  # its hour is still to come
                nxt = min(nxt, due)
                continue
            nxt = 0  # look again until MISSION_CURRENT says it moved on
            sent = self._gated.get(i)
            if sent is not None and sent[0] == seq and now - sent[1] < GATE_RETRY_S:
                continue  # asked already
            lk.send(gcs.mavlink.MAVLink_mission_set_current_message(lk.sysid, lk.compid, seq + 1))
            if sent is not None and sent[0] == seq:
                lk.retried(f"hour gate: MISSION_SET_CURRENT {seq + 1} repeated")
            self._gated[i] = (seq, now)
            self.log.event(
                LOG_INFO,
                f"uav{i}: {items[k].hour:02d}:00 began during its wait (item {seq}): on to item {seq + 1}",
                self.clock.last[i],
            )
        self._next_gate_ns = nxt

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

    def run_unplugs(self, sim: float) -> None:
        while self._unplugs and sim >= self._unplugs[0][1]:
            i, _at, wall_s = self._unplugs.pop(0)
            if not self.fleet.unplug(i, wall_s):
                self.event(LOG_WARN, f"uav{i}: cannot unplug: no embedded twin", kind="unplug")
                continue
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
        if self.cfg.attach:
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
        cap = self.plan.scenario.battery.capacity_wh
        for i, (b, want) in enumerate(zip(self.batt, self.start_wh, strict=True)):
            if not math.isnan(b) and abs(b - want) > BATTERY_TOL_FRAC * cap:
                raise UavTwinError(
                    f"the plan's scenario does not fit the vehicles: vehicle {i} starts with {b:.1f} Wh, "
                    f"the plan's uav{i} with {want:.1f} Wh"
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

        Returns None, or the reason (``StopRequest.reason``, e.g. "SIGTERM") when stopped early."""
        stop = self.stop
        out = self.cfg.output
        silent_s = self.cfg.link.silent_s
        stopped: str | None = None
        bar = None
        if out.progress and not self.quiet and sys.stderr.isatty():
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
        end_margin = 1.0 if self.cfg.faults.link is None else 60.0
        progress_wall = time.monotonic()
        end_ns = self.clock.epoch_ns + int(end_s * 1e9)
        try:
            fc = self.fleet.clock
            pace = fc is not None and fc.is_max
            lead = self.cfg.twin.max_lead_s
            while True:
                if stop is not None and stop.is_set():
                    stopped = stop.reason or "stop"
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
                self.run_unplugs(sim)
                if self.deviations is not None:
                    self.deviations.check_hours(sim)
                self.gate_hours(gs)
                if pace:
                    # backpressure for the embedded twin at speed max: it may run at most `lead`
                    # simulated seconds ahead of what we logged (UDP would drop what we can't read)
                    # (in 10 s steps, so a twin in another process gets a line per 10 s; never past the
                    # end of the day: the log holds the day and its end samples, nothing after)
                    fc.set_limit(min(math.floor((sim + lead) / 10.0) * 10.0, end_s + end_margin))
                for i in range(self.N):
                    if not self.silent[i] and now - self.last_hb[i] > silent_s:
                        self.silent[i] = True
                        self._silent_at[i] = now
                        self.event(LOG_WARN, f"uav{i}: silent for {silent_s:g} s (no HEARTBEAT)")
                if n == 0:
                    all_quiet_since = all_quiet_since or now
                    if now - all_quiet_since > max(120.0, 10 * silent_s):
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
                    if now - end_wall > out.end_grace_s:
                        break
                # held at the end of the day (speed max) with a vehicle's last samples lost on the way
                # (a lossy link): nothing more will come
                if self.clock.last != last_seen:
                    last_seen, progress_wall = list(self.clock.last), now
                elif pace and sim + lead >= end_s and now - progress_wall > out.end_grace_s + 1.0:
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
        day = self.summary
        for i, items in enumerate(day.missions if day is not None else []):
            due = [k for k, it in enumerate(items) if it.kind != HOME and it.expect_s <= day.end_s]
            missed = [k for k in due if k not in day.reached[i]]
            if missed and not self.cfg.attach:
                self.event(
                    LOG_WARN, f"uav{i}: {len(missed)} mission item(s) never reached (first: {missed[0]})", t
                )
        self.event(LOG_INFO, "end of the planned day", t)
        return None
