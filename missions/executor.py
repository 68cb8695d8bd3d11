"""Fly a plan's day: missions up, start, watch every vehicle, log everything, summarise.

:func:`run_plan` is ``uav-twin run``.  It listens on one UDP endpoint per UAV, starts the
embedded twin (:class:`twin.fleet.FleetEmulator`, paused at 00:00) unless ``connect`` names
vehicles that already run, uploads every UAV's mission concurrently (read back and
compared), sends MISSION_START, and then, until the end of the plan's last hour, logs every
MAVLink message to the MCAP log (:mod:`missions.mcaplog`) and watches heartbeats, mission
progress, battery and level against the plan's prediction.

:class:`DaySummary` turns the logged telemetry into the measured-vs-predicted summary.  It is
fed the exact dicts that go into the log, so ``uav-twin replay`` (which feeds it the decoded
log) reproduces the live summary exactly.
"""

from __future__ import annotations

import calendar
import contextlib
import dataclasses
import datetime as dt
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d

from uav_twin.missions import gcs
from uav_twin.missions.items import COMMAND_NAMES, MissionItem, home_xy, level_of_alt, plan_missions
from uav_twin.missions.mcaplog import McapLog, scene_entity
from uav_twin.missions.plan import Plan
from uav_twin.twin import physics
from uav_twin.twin.errors import UavTwinError
from uav_twin.twin.evaluate import min_serving
from uav_twin.twin.io import atomic_write_text

SUMMARY_FORMAT = "uav-twin.summary/1"
#: MAVLink messages the summary reads (live and in replay)
SUMMARY_INPUTS = (
    "NAMED_VALUE_FLOAT",
    "GLOBAL_POSITION_INT",
    "MISSION_ITEM_REACHED",
    "BATTERY_STATUS",
    "MISSION_CURRENT",  # items whose MISSION_ITEM_REACHED was lost on a lossy link
)
BATTERY_TOL_FRAC = 0.01  # deviation warning: 1 % of capacity
LATE_TOL_S = 60.0  # an item reached more than this after its expected time is late (sim s)
SILENT_S = 3.0  # heartbeat silence warning (wall s)
MAX_GAP_S = 120.0  # telemetry gap (sim s) across an hour boundary beyond which that boundary is not observed
LOG_INFO, LOG_WARN, LOG_ERROR = 2, 3, 4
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


def day_epoch_ns(plan: Plan) -> int:
    day = dt.date.fromisoformat(plan.scenario.site.date)
    return int(calendar.timegm(day.timetuple())) * 1_000_000_000


# --------------------------------------------------------------------------- the summary
class _Series:
    """Samples (t, v) of one quantity of one UAV, with values at hour boundaries interpolated."""

    __slots__ = ("_next_b", "_prev_t", "_prev_v", "_step", "at_b", "gaps", "t", "v")

    def __init__(self, n_hours: int, step: bool = False):
        self.t: list[float] = []
        self.v: list[float] = []
        self._prev_t = -math.inf
        self._prev_v = math.nan
        self._next_b = 1  # boundary index: b * 3600 s (end of hour b - 1)
        self.at_b = [math.nan] * (n_hours + 1)  # value at b * 3600 (at_b[0] = first sample)
        self._step = step  # step: hold the last value (levels); else linear interpolation
        self.gaps: set[int] = set()  # boundaries inside a telemetry gap > MAX_GAP_S (interpolated, not seen)

    def add(self, t: float, v: float) -> list[int]:
        """Add a sample; returns the boundaries it completed."""
        done = []
        if t < self._prev_t:
            return done  # out of order sample: ignore
        if not self.t:  # first sample: boundaries before it were not observed (attach, cut log)
            if t <= 0.0:
                self.at_b[0] = v
            while self._next_b < len(self.at_b) and self._next_b * 3600.0 < t:
                self._next_b += 1
        while self._next_b < len(self.at_b) and t >= self._next_b * 3600.0:
            b = self._next_b * 3600.0
            if t != b and self.t and t - self._prev_t > MAX_GAP_S:
                self.gaps.add(self._next_b)  # the link was silent across it: a value in between, not seen
            if t == b or not self.t:
                self.at_b[self._next_b] = v
            elif self._step:
                self.at_b[self._next_b] = self._prev_v
            else:
                w = (b - self._prev_t) / (t - self._prev_t)
                self.at_b[self._next_b] = self._prev_v + w * (v - self._prev_v)
            done.append(self._next_b)
            self._next_b += 1
        self.t.append(t)
        self.v.append(v)
        self._prev_t, self._prev_v = t, v
        return done


class DaySummary:
    """Measured-vs-predicted day, from telemetry alone.

    ``feed(uav, t_ns, msgname, fields)`` takes every message of :data:`SUMMARY_INPUTS`;
    it returns the deviation events it found (hour ends: battery off by more than 1 % of
    capacity, wrong level; late items).  :meth:`result` gives the summary document.
    """

    def __init__(self, plan: Plan, missions: list[list[MissionItem]] | None = None):
        self.plan = plan
        s = plan.scenario
        self.T, self.N = plan.n_hours, plan.n_uavs
        self.epoch_ns = day_epoch_ns(plan)
        self.missions = missions if missions is not None else plan_missions(plan)
        self.cap = s.battery.capacity_wh
        self.pred_batt = np.asarray(
            plan.predicted.get("battery_wh") or plan.evaluate().battery_end_wh.tolist()
        )
        self.ev = plan.evaluate()
        self.schedule = plan.schedule_array()  # what each hour's level is checked against
        T, N = self.T, self.N
        self.batt = [_Series(T) for _ in range(N)]
        self.batt_status = [_Series(T) for _ in range(N)]
        self.harv = [_Series(T) for _ in range(N)]
        self.used = [_Series(T) for _ in range(N)]
        self.alt = [_Series(T, step=True) for _ in range(N)]
        self.reached: list[dict[int, float]] = [{} for _ in range(N)]
        self.late: list[list[int]] = [[] for _ in range(N)]
        self.inferred = [0] * N  # items known reached from MISSION_CURRENT only (their REACHED was lost)
        self.seq_offset = [0] * N  # re-planned: the vehicle's seq k is item seq_offset + k of self.missions
        self.replanned_from: int | None = None

    def replace_tail(self, uav: int, hour: int, items: list[MissionItem], tail: list[MissionItem]) -> None:
        """UAV ``uav`` now flies ``tail`` (its new mission, hours >= ``hour``): the summary checks the
        items of the old mission before ``hour`` and then the new ones."""
        keep = [it for it in self.missions[uav] if it.hour < hour]
        self.missions[uav] = keep + list(tail)
        self.seq_offset[uav] = len(keep)
        self.reached[uav] = {k: t for k, t in self.reached[uav].items() if k < len(keep)}
        self.late[uav] = [k for k in self.late[uav] if k < len(keep)]

    def replace_schedule(self, schedule: Any, pred_batt: Any) -> None:
        """The schedule and predicted battery the remaining hours are checked against (re-planned)."""
        self.schedule = np.asarray(schedule, dtype=np.int64)
        self.pred_batt = np.asarray(pred_batt, dtype=float)

    def t_s(self, t_ns: int) -> float:
        return (t_ns - self.epoch_ns) / 1e9

    def feed(self, uav: int, t_ns: int, name: str, d: dict[str, Any]) -> list[tuple[int, str]]:
        if not 0 <= uav < self.N:
            return []
        t = (t_ns - self.epoch_ns) / 1e9
        events: list[tuple[int, str]] = []
        if name == "NAMED_VALUE_FLOAT":
            key = d["name"]
            if key == "BATT_WH":
                for b in self.batt[uav].add(t, d["value"]):
                    events += self._check_battery(uav, b)
            elif key == "E_HARV":
                self.harv[uav].add(t, d["value"])
            elif key == "E_USED":
                self.used[uav].add(t, d["value"])
        elif name == "GLOBAL_POSITION_INT":
            for b in self.alt[uav].add(t, d["relative_alt"] / 1000.0):
                events += self._check_level(uav, b)
        elif name == "BATTERY_STATUS":
            if d["battery_remaining"] >= 0:
                self.batt_status[uav].add(t, d["battery_remaining"] / 100.0 * self.cap)
        elif name == "MISSION_CURRENT":
            off = self.seq_offset[uav]
            upto = d["seq"] + off  # items before the current one are done
            if d.get("mission_state") == gcs.mavlink.MISSION_STATE_COMPLETE:
                upto = len(self.missions[uav])
            r = self.reached[uav]
            for k in range(off, min(upto, len(self.missions[uav]))):
                if k not in r:
                    r[k] = t
                    self.inferred[uav] += 1
        elif name == "MISSION_ITEM_REACHED":
            seq = d["seq"] + self.seq_offset[uav]
            if seq not in self.reached[uav]:
                self.reached[uav][seq] = t
                items = self.missions[uav]
                if 0 <= seq < len(items):
                    it = items[seq]
                    if t > it.expect_s + LATE_TOL_S:
                        self.late[uav].append(seq)
                        events.append(
                            (
                                LOG_WARN,
                                f"uav{uav}: item {seq} {COMMAND_NAMES.get(it.command, it.command)} "
                                f"reached {t - it.expect_s:.0f} s late (hour {it.hour})",
                            )
                        )
        return events

    def _battery_series(self, uav: int) -> _Series:
        return self.batt[uav] if self.batt[uav].t else self.batt_status[uav]

    def _check_battery(self, uav: int, b: int) -> list[tuple[int, str]]:
        h = b - 1
        if not 0 <= h < self.T:
            return []
        meas = self.batt[uav].at_b[b]
        pred = float(self.pred_batt[h][uav])
        if (
            b not in self.batt[uav].gaps
            and math.isfinite(meas)
            and abs(meas - pred) > BATTERY_TOL_FRAC * self.cap
        ):
            return [
                (
                    LOG_WARN,
                    f"uav{uav}: battery {meas:.1f} Wh at end of hour {h}, plan predicted {pred:.1f} Wh "
                    f"({(meas - pred) / self.cap * 100:+.1f} % of capacity)",
                )
            ]
        return []

    def _check_level(self, uav: int, b: int) -> list[tuple[int, str]]:
        h = b - 1
        if not 0 <= h < self.T:
            return []
        if b in self.alt[uav].gaps:
            return []  # not observed (a silent link across the hour's end)
        lv = level_of_alt(self.plan.scenario, self.alt[uav].at_b[b])
        want = int(self.schedule[h][uav])
        if lv != want:
            names = physics.LEVEL_NAMES
            got = names[lv] if lv >= 0 else f"{self.alt[uav].at_b[b]:.0f} m"
            return [(LOG_WARN, f"uav{uav}: at {got} at end of hour {h}, plan says {names[want]}")]
        return []

    def levels_at(self, b: int, fallback: Any) -> np.ndarray:
        """[N] each UAV's level at the start of hour ``b`` from its logged altitude; ``fallback[i]``
        where the altitude is unknown or between levels."""
        s = self.plan.scenario
        lv = np.array(
            [level_of_alt(s, a) if math.isfinite(a := self.alt[i].at_b[b]) else -1 for i in range(self.N)]
        )
        return np.where(lv >= 0, lv, fallback)

    def result(self) -> dict[str, Any]:
        plan, T, N = self.plan, self.T, self.N
        s = plan.scenario
        heights = s.heights
        levels = np.full((T, N), -1, dtype=int)
        batt = np.full((T, N), np.nan)
        harv = np.full((T, N), np.nan)
        used = np.full((T, N), np.nan)
        for i in range(N):
            bs = self._battery_series(i)
            for h in range(T):
                levels[h, i] = level_of_alt(s, self.alt[i].at_b[h + 1])
                batt[h, i] = bs.at_b[h + 1]
                if self.harv[i].t:
                    harv[h, i] = self.harv[i].at_b[h + 1] - self.harv[i].at_b[h]
                if self.used[i].t:
                    used[h, i] = self.used[i].at_b[h + 1] - self.used[i].at_b[h]
        start_b = np.array([self._battery_series(i).at_b[0] for i in range(N)])
        if np.isnan(used).all() and not np.isnan(batt).all():
            # no counters: consumption from the battery balance (exact when nothing spills at capacity)
            prev = np.vstack([start_b[None, :], batt[:-1]])
            harv = np.where(np.isnan(harv), 0.0, harv)
            used = harv - (batt - prev)
        sched = self.schedule
        observed = ~np.isnan(batt).all(axis=1) | (levels >= 0).any(axis=1)  # hours whose end was seen
        alts = np.array([[self.alt[i].at_b[h + 1] for i in range(N)] for h in range(T)]).reshape(T, N)
        gap = np.array([[h + 1 in self.alt[i].gaps for i in range(N)] for h in range(T)]).reshape(T, N)
        seen = observed[:, None] & ~np.isnan(alts) & ~gap  # [T, N]: that UAV's hour end was seen (not silent)
        n_srv = (levels == physics.SERVE).sum(axis=1)
        served_map = np.asarray(plan.served_users)
        served = served_map[np.arange(T), np.minimum(n_srv, served_map.shape[1] - 1)]
        total = np.asarray(plan.total_users)
        mins = min_serving(plan.served_users, plan.total_users, s.service.p_min)
        e_min = physics.e_min(s, sched)
        pred = self.pred_batt
        ev = self.ev
        hours = []
        for h in range(T):
            dev = batt[h] - pred[h]
            hours.append(
                {
                    "hour": h,
                    "observed": bool(observed[h]),
                    "n_serving": int(n_srv[h]),
                    "n_serving_planned": int((sched[h] == physics.SERVE).sum()),
                    "min_serving": int(mins[h]),
                    "served_users": _r(served[h]),
                    "served_users_planned": _r(ev.served_users[h]),
                    "total_users": _r(total[h]),
                    "service_rate": _r(served[h] / total[h] if total[h] > 0 else 1.0),
                    "service_ok": bool(served[h] >= s.service.p_min * total[h] - 1e-9),
                    "harvest_wh": _r(np.nansum(harv[h])),
                    "harvest_wh_predicted": _r(ev.harvest_wh[h].sum()),
                    "consumption_wh": _r(np.nansum(used[h])),
                    "consumption_wh_predicted": _r(ev.consumption_wh[h].sum()),
                    "sustainable": bool(np.all(batt[h] >= e_min[h] - BATTERY_TOL_FRAC * self.cap)),
                    "battery_wh": [_r(v) for v in batt[h]],
                    "battery_wh_predicted": [_r(v) for v in pred[h]],
                    "max_battery_dev_wh": _r(np.nanmax(np.abs(dev)) if not np.isnan(dev).all() else math.nan),
                    "levels": [int(v) for v in levels[h]],
                    "levels_planned": [int(v) for v in sched[h]],
                }
            )
        firsts = [ser.t[0] for ser in self.alt if ser.t]
        t_first = min(firsts) - 60.0 if firsts else math.inf  # an item reached just before the first sample
        uavs = []
        for i in range(N):
            dev = batt[:, i] - pred[:, i]
            items = self.missions[i]
            uavs.append(
                {
                    "uav": i,
                    "battery_end_wh": _r(batt[-1, i]),
                    "battery_end_wh_predicted": _r(pred[-1, i]),
                    "max_battery_dev_wh": _r(np.nanmax(np.abs(dev)) if not np.isnan(dev).all() else math.nan),
                    "max_battery_dev_pct": _r(
                        np.nanmax(np.abs(dev)) / self.cap * 100 if not np.isnan(dev).all() else math.nan
                    ),
                    "within_1pct": bool(
                        not np.isnan(dev[seen[:, i]]).any()
                        and np.all(np.abs(dev[seen[:, i]]) <= BATTERY_TOL_FRAC * self.cap)
                    ),
                    "harvest_wh": _r(np.nansum(harv[:, i])),
                    "harvest_wh_predicted": _r(ev.harvest_wh[:, i].sum()),
                    "consumption_wh": _r(np.nansum(used[:, i])),
                    "consumption_wh_predicted": _r(ev.consumption_wh[:, i].sum()),
                    "items": len(items),
                    "items_reached": sum(1 for k in self.reached[i] if 0 <= k < len(items)),
                    # items due while the log was watching (all of them, unless it attached mid-day)
                    "items_missed": sum(
                        1 for k, it in enumerate(items) if it.expect_s >= t_first and k not in self.reached[i]
                    ),
                    "items_late": len(self.late[i]),
                    "items_inferred": self.inferred[i],
                    "hours_off_level": int((levels[seen[:, i], i] != sched[seen[:, i], i]).sum()),
                    "hours_unobserved": int((observed & ~seen[:, i]).sum()),
                    "lowest_level_alt_m": _r(min(heights)),
                }
            )
        C = s.service.c_energy
        tot_h = float(np.nansum(harv))
        tot_u = float(np.nansum(used))
        totals = {
            "served_users": _r(served.sum()),
            "served_users_predicted": _r(ev.served_users.sum()),
            "harvest_wh": _r(tot_h),
            "harvest_wh_predicted": _r(ev.harvest_wh.sum()),
            "consumption_wh": _r(tot_u),
            "consumption_wh_predicted": _r(ev.consumption_wh.sum()),
            "objective": _r(served.sum() + C * (tot_h - tot_u)),
            "objective_predicted": _r(ev.objective),
            "service_ok_hours": int(sum(h["service_ok"] for h in hours if h["observed"])),
            "sustainable_hours": int(sum(h["sustainable"] for h in hours if h["observed"])),
            "hours": T,
            "schedule_followed": bool(observed.any() and (levels[seen] == sched[seen]).all()),
            "uav_hours_unobserved": int((observed[:, None] & ~seen).sum()),  # a silent link at the hour end
            "hours_observed": int(observed.sum()),
            "battery_within_1pct": bool(all(u["within_1pct"] for u in uavs)),
            "items_late": int(sum(u["items_late"] for u in uavs)),
            "items_missed": int(sum(u["items_missed"] for u in uavs)),
        }
        return {
            "format": SUMMARY_FORMAT,
            "plan": {"generator": plan.generator, "created": plan.created, "n_uavs": N, "n_hours": T},
            "totals": totals,
            "hours": hours,
            "uavs": uavs,
        }


def _r(v: Any, nd: int = 4) -> float | None:
    v = float(v)
    return None if not math.isfinite(v) else round(v, nd)


def format_summary(summary: dict[str, Any]) -> str:
    """The printed table: per hour, per UAV, totals."""
    lines = []
    lines.append(
        "hour  serving(min)  served/total   rate   ok  harvest Wh (pred)   used Wh (pred)   max|dB| Wh"
    )
    for h in summary["hours"]:
        srv = f"{h['n_serving']:>2}/{h['n_serving_planned']:<2}({h['min_serving']:>2})"
        lines.append(
            f"{h['hour']:>4}  {srv:<12}  {_f(h['served_users'], 0):>5}/{_f(h['total_users'], 0):<6}  "
            f"{_f(h['service_rate'], 3):>5}  {'y' if h['service_ok'] else 'N'}"
            f"{'' if h['sustainable'] else '!'}"
            f"  {_f(h['harvest_wh'], 1):>8} ({_f(h['harvest_wh_predicted'], 1):>7})"
            f"  {_f(h['consumption_wh'], 1):>7} ({_f(h['consumption_wh_predicted'], 1):>7})"
            f"  {_f(h['max_battery_dev_wh'], 2):>8}"
        )
    lines.append("")
    lines.append(
        "uav  battery end Wh (pred)   max dev %  harvest Wh (pred)   used Wh (pred)   items reached/late  off"
    )
    for u in summary["uavs"]:
        lines.append(
            f"{u['uav']:>3}  {_f(u['battery_end_wh'], 1):>8} ({_f(u['battery_end_wh_predicted'], 1):>7})"
            f"  {_f(u['max_battery_dev_pct'], 2):>8}{'' if u['within_1pct'] else '!'}"
            f"  {_f(u['harvest_wh'], 1):>8} ({_f(u['harvest_wh_predicted'], 1):>7})"
            f"  {_f(u['consumption_wh'], 1):>7} ({_f(u['consumption_wh_predicted'], 1):>7})"
            f"  {u['items_reached']:>3}/{u['items']:<3} {u['items_late']:>3}  {u['hours_off_level']:>3}"
        )
    t = summary["totals"]
    dev = summary.get("deviation")
    if dev:
        lines.append("")
        for fc in dev["forecasts"]:
            f = fc["forecast"]
            lines.append(
                f"deviation at {fc['at_h']:.2f} h ({fc['trigger']}): as planned from "
                f"{fc['state_at_hour']:02d}:00 objective {_f(f['objective'], 2)}, "
                f"served {_f(f['served_users'], 1)}: {fc['breaks'] or 'holds'}"
            )
            if fc.get("replanned"):
                g = fc["replan_forecast"]
                lines.append(
                    f"  re-planned: objective {_f(g['objective'], 2)}, served {_f(g['served_users'], 1)}: "
                    f"{fc.get('replan_breaks') or 'holds'}"
                )
    run = summary.get("run", {})
    if run.get("retries", {}).get("total") or run.get("silences"):
        lines.append(
            f"link: {run['retries']['total']} protocol retries, {len(run.get('silences', []))} silence(s), "
            f"{run.get('missions_lost', 0)} mission(s) lost, "
            f"{run.get('missions_uploaded', 0)} uploaded in flight"
        )
    lines.append("")
    lines.append(
        f"objective {_f(t['objective'], 2)} (plan {_f(t['objective_predicted'], 2)}); "
        f"served {_f(t['served_users'], 1)}"
        f" (plan {_f(t['served_users_predicted'], 1)}); service ok {t['service_ok_hours']}/{t['hours']} h;"
        f" sustainable {t['sustainable_hours']}/{t['hours']} h; schedule followed: {t['schedule_followed']};"
        f" battery within 1 %: {t['battery_within_1pct']}"
    )
    return "\n".join(lines)


def _f(v: Any, nd: int) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def summary_path(log_path: str | Path) -> Path:
    """``summary.json`` beside the log."""
    return Path(log_path).parent / "summary.json"


# --------------------------------------------------------------------------- the run
@dataclass
class RunOptions:
    speed: float | None = 720.0  # None: as fast as possible
    base_port: int = 14540
    connect: list[str] | None = None
    answer_timeout_s: float = 15.0  # a vehicle that sends no HEARTBEAT in this long never answered
    silent_s: float = SILENT_S
    location_every_s: float = 30.0  # sim s between LocationFix / FrameTransform per UAV
    scene_every_s: float = 30.0  # sim s between SceneUpdates
    flush_every_s: float = 1.0  # wall s between MCAP chunk flushes
    progress: bool = True
    print_summary: bool = True
    end_grace_s: float = 2.0  # wall s to wait for the end-of-day samples
    max_lead_s: float = 120.0  # speed max, embedded twin: how far (sim s) it may run ahead of the log
    twin_process: bool = True  # embedded twin in its own process (its own GIL: runs beside the executor)
    on_stop: str = "land"  # SIGINT/SIGTERM (stop_event) during the day: "land" or "hold" every UAV
    stop_event: Any = None  # a threading.Event: set it to end the day early, cleanly
    attach: bool = (
        False  # vehicles already fly this plan (e.g. after a killed run): no upload if they hold it
    )
    signing_key: bytes | None = None  # MAVLink 2 signing of everything we send
    quiet: bool = False
    # --- faults of the embedded twin (issue 7); vehicle indices 0-based
    link_faults: Any = None  # twin.netem.LinkFaults for the links of `faulty_uavs` (None: all) both ways
    faulty_uavs: set[int] | None = None
    fault_seed: int = 0
    faults: list[Any] = field(default_factory=list)  # twin.faults.VehicleFault, applied by the twin
    twin_scenario: Any = None  # the scenario the twin flies (e.g. with --cloud); None: the plan's
    unplugs: list[tuple[int, float, float]] = field(default_factory=list)  # (uav, at sim s, wall s)
    protocol_timeout_s: float = 1.5  # per mission / command protocol step (the protocol's default)
    upload_attempts: int = 3  # whole mission uploads per vehicle (each with the protocol's 5 retries)
    # --- deviations and re-planning
    replanner: Any = None  # missions.replan.Replanner: re-plan the rest of the day when it breaks


@dataclass
class RunResult:
    summary: dict[str, Any]
    log_path: Path
    summary_path: Path
    messages: int
    wall_s: float
    warnings: list[str] = field(default_factory=list)
    mcap_bytes: int = 0


class _Clock:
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


def _fleet_mismatch(plan: Plan, n_links: int) -> str | None:
    if n_links != plan.n_uavs:
        return f"the plan's fleet has {plan.n_uavs} UAVs but {n_links} vehicles were given (--connect)"
    return None


def run_plan(plan: Plan, out: str | Path, opts: RunOptions | None = None) -> RunResult:
    """Fly ``plan``'s day; write the MCAP log at ``out`` and ``summary.json`` beside it.

    Raises :class:`UavTwinError` (one line) for bad input: a fleet that does not fit, a port in
    use, a vehicle that never answers, a mission the vehicle refuses.  The log is then closed and
    readable and no summary is written.
    """
    opts = opts or RunOptions()
    out = Path(out)
    wall0 = time.monotonic()
    N, T = plan.n_uavs, plan.n_hours
    epoch_ns = day_epoch_ns(plan)
    if opts.connect:
        bad = _fleet_mismatch(plan, len(opts.connect))
        if bad:
            raise UavTwinError(bad)
        endpoints = [gcs.parse_url(u) for u in opts.connect]
    else:
        endpoints = [("127.0.0.1", opts.base_port + i) for i in range(N)]
    if out.exists() and out.is_dir():
        raise UavTwinError(f"--out {out}: is a folder; give a file name such as {out / 'day.mcap'}")
    spath = summary_path(out)
    missions = plan_missions(plan)

    gs = gcs.GroundStation.listen(endpoints)  # port in use -> LinkError, before anything else starts
    if opts.signing_key is not None:
        from uav_twin.twin.signing import enable_signing

        for lk in gs.links:
            enable_signing(lk.mav, opts.signing_key, link_id=lk.index)
    fleet = None
    log: McapLog | None = None
    warnings: list[str] = []
    try:
        with contextlib.suppress(FileNotFoundError):
            old = json.loads(spath.read_text()) if spath.exists() else None
            if old and old.get("log") == out.name:
                spath.unlink()  # the log it summarised is being replaced
        try:
            log = McapLog(out, flush_every_s=opts.flush_every_s)
        except Exception as err:
            raise UavTwinError(f"--out {out}: cannot write the log ({err})") from None
        _write_header(log, plan, missions, epoch_ns, opts)
        if not opts.connect and not opts.attach:
            fleet = _start_fleet(plan, opts)
        clock = _Clock(epoch_ns, N, getattr(fleet, "clock", None) if fleet is not None else None)
        ex = _Watch(plan, missions, log, clock, opts, warnings)
        ex.fleet = fleet
        gs.on_message = ex.on_message
        for lk in gs.links:
            lk.on_retry = ex.on_retry
            lk.timeout_s = opts.protocol_timeout_s

        silent = gs.wait_heartbeats(opts.answer_timeout_s)
        if silent:
            lk = silent[0]
            more = f" (and {len(silent) - 1} more)" if len(silent) > 1 else ""
            raise gcs.LinkError(
                f"vehicle {lk.index} (udp {lk.host}:{lk.port}) never answered: no HEARTBEAT in "
                f"{opts.answer_timeout_s:g} s{more}"
            )
        ex.check_fleet(gs)
        held = _held_missions(gs, missions) if opts.attach else [False] * N
        todo = [i for i in range(N) if not held[i]]
        if todo:
            sub = gcs.GroundStation([gs.links[i] for i in todo])
            sub.on_message = gs.on_message
            errors = gcs.upload_and_verify(sub, [missions[i] for i in todo], attempts=opts.upload_attempts)
            for i, e in zip(todo, errors, strict=True):
                if e:
                    raise gcs.LinkError(f"vehicle {i} (udp {gs.links[i].host}:{gs.links[i].port}): {e}")
        if opts.attach:
            ex.event(LOG_INFO, f"attached: {sum(held)} UAV(s) hold their mission, {len(todo)} re-uploaded")
        else:
            ex.event(
                LOG_INFO, f"missions uploaded and verified: {sum(len(m) for m in missions)} items on {N} UAVs"
            )
        fc = clock.fleet_clock
        if fc is not None and getattr(fc, "is_max", False) and hasattr(fc, "set_limit"):
            # the first MISSION_START resumes the clock: hold it at 00:00 until every UAV has started
            fc.set_limit(0.0)
            if isinstance(fleet, FleetProcess):
                fleet.stats()  # a round trip: the child has applied the limit
        starts = [
            gcs.Command(
                link=lk,
                command=gcs.mavlink.MAV_CMD_MISSION_START,
                params=(float(ex.current[lk.index]) if opts.attach else 0.0, float(len(m) - 1)),
            )
            for lk, m in zip(gs.links, missions, strict=True)
            # a UAV that stays on the ground all day has no mission; attached, one that flies it goes on
            if m and not (opts.attach and held[lk.index] and ex.mode[lk.index] == "AUTO.MISSION")
        ]
        gs.run_all(starts, deadline_s=30.0)
        for c in starts:  # a lost ack on a lossy link: the vehicle may have started anyway; ask again
            if c.error and "not acknowledged" in c.error and opts.upload_attempts > 1:
                c.link.retried(f"command MISSION_START repeated ({c.error})")
                again = gcs.Command(link=c.link, command=c.command, params=c.params)
                gs.run_all([again], deadline_s=30.0)
                c.error = again.error
        for c in starts:
            if c.error:
                raise gcs.LinkError(f"vehicle {c.link.index}: MISSION_START: {c.error}")
        if fleet is not None and hasattr(fleet, "clock"):
            fleet.clock.resume()  # also when no UAV has a mission (nothing was started)
        ex.event(LOG_INFO, "mission started on every UAV")
        stopped = ex.fly(gs, T * 3600.0)
        if stopped:
            _stop_vehicles(gs, ex, opts.on_stop)
        if fleet is not None and hasattr(fleet, "set_muted"):
            fleet.set_muted(True)  # the twin stops sending: drain what is on the way, then count
            quiet_end = time.monotonic() + 0.15
            while time.monotonic() < quiet_end:
                gs.poll(0.02)
        summary = ex.summary.result()
        summary["log"] = out.name
        summary["run"] = {
            "speed": "max" if opts.speed is None else opts.speed,
            "wall_s": round(time.monotonic() - wall0, 3),
            "messages_logged": log.messages,
            "mavlink_messages": ex.rx,
            "warnings": len(warnings),
            "connect": list(opts.connect or []),
            "bad_frames": sum(lk.bad[0] for lk in gs.links),
            "attached": bool(opts.attach),
            "signed": opts.signing_key is not None,
            "retries": {
                "total": sum(lk.retries for lk in gs.links),
                "per_uav": [lk.retries for lk in gs.links],
                "items_inferred": sum(ex.summary.inferred),
            },
            "missions_uploaded": ex.uploads,
            "missions_lost": ex.missions_lost,
            "silences": ex.silences,
        }
        if opts.link_faults is not None or opts.faults or opts.unplugs:
            summary["run"]["faults"] = {
                "link": None if opts.link_faults is None else dict(vars(opts.link_faults)),
                "faulty_uavs": None if opts.faulty_uavs is None else sorted(opts.faulty_uavs),
                "vehicle": [[f.uav, f.at_s, f.kind, f.value] for f in opts.faults],
                "unplugs": [list(u) for u in opts.unplugs],
            }
        if ex.forecasts or ex.replans:
            summary["deviation"] = {
                "forecasts": ex.forecasts,
                "replans": ex.replans,
                "planned": ex.planned_outcome,
            }
        if stopped:
            summary["run"]["stopped"] = {
                "signal": stopped,
                "at_h": round((clock.now_ns() - epoch_ns) / 3.6e12, 4),
                "on_stop": opts.on_stop,
            }
        if fleet is not None and hasattr(fleet, "stats"):
            with contextlib.suppress(Exception):
                st = fleet.stats()
                summary["run"]["twin_frames_sent"] = int(st["frames_sent"])
                summary["run"]["twin_heartbeat_max_gap_s"] = round(st["heartbeat_max_gap_s"], 3)
                # frames the twin put on the wire that we never got (link faults drop before the wire)
                summary["run"]["mavlink_lost"] = int(st["frames_sent"]) - ex.rx
                summary["run"]["link_lost"] = {
                    k: int(st.get(k, 0)) for k in ("tx_lost", "rx_lost", "tx_unplugged", "rx_unplugged")
                }
        log.metadata("summary", {"json": json.dumps(summary)})
        log.close()
        atomic_write_text(spath, json.dumps(summary, indent=1) + "\n")
        if opts.print_summary and not opts.quiet:
            print(format_summary(summary))
            print(
                f"log: {out} ({out.stat().st_size / 1e6:.1f} MB, {log.messages} messages); summary: {spath}"
            )
        return RunResult(
            summary=summary,
            log_path=out,
            summary_path=spath,
            messages=log.messages,
            wall_s=time.monotonic() - wall0,
            warnings=warnings,
            mcap_bytes=out.stat().st_size,
        )
    except BaseException as err:
        if log is not None and not log.closed:
            with contextlib.suppress(Exception):
                msg = str(err) if isinstance(err, UavTwinError) else f"aborted: {type(err).__name__}"
                log.event(LOG_ERROR, msg, epoch_ns)
            with contextlib.suppress(Exception):
                log.close()
        raise
    finally:
        if fleet is not None:
            with contextlib.suppress(Exception):
                fleet.stop()
        gs.close()
        if log is not None and not log.closed:
            log.close()


def _held_missions(gs: gcs.GroundStation, missions: list[list[MissionItem]]) -> list[bool]:
    """Attach: which vehicles already hold exactly their mission (downloaded and compared)."""
    downs = [gcs.Download(link=lk) for lk in gs.links]
    gs.run_all(downs)
    return [
        d.error is None and [it.key() for it in d.items] == [it.key() for it in m]
        for d, m in zip(downs, missions, strict=True)
    ]


def _stop_vehicles(gs: gcs.GroundStation, ex: _Watch, on_stop: str) -> None:
    """End of a stopped day: every UAV lands where it is, or holds (PX4 AUTO.LOITER)."""
    M = gcs.mavlink
    if on_stop == "land":
        cmds = [
            gcs.Command(
                link=lk,
                command=M.MAV_CMD_NAV_LAND,
                params=(0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan),
                retries=2,
            )
            for lk in gs.links
        ]
    else:
        cmds = [
            gcs.Command(
                link=lk,
                command=M.MAV_CMD_DO_SET_MODE,
                params=(float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), 4.0, 3.0),
                retries=2,
            )
            for lk in gs.links
        ]
    gs.run_all(cmds, deadline_s=15.0)
    for c in cmds:
        what = "land" if on_stop == "land" else "hold"
        if c.error:
            ex.event(LOG_WARN, f"uav{c.link.index}: told to {what}: {c.error}", kind="stop")
        else:
            ex.event(LOG_INFO, f"uav{c.link.index}: told to {what}: accepted")


def _write_header(
    log: McapLog, plan: Plan, missions: list[list[MissionItem]], epoch_ns: int, opts: RunOptions
):
    plan_json = json.dumps(plan.to_dict())
    scen_json = json.dumps(plan.scenario.to_dict())
    log.metadata("plan", {"json": plan_json, "n_uavs": str(plan.n_uavs), "n_hours": str(plan.n_hours)})
    log.metadata("scenario", {"json": scen_json})
    log.metadata(
        "run",
        {
            "speed": "max" if opts.speed is None else str(opts.speed),
            "connect": " ".join(opts.connect or []),
            "started_utc": dt.datetime.now(dt.UTC).isoformat(),
            "missions": json.dumps([[it.to_dict() for it in m] for m in missions]),
        },
    )
    log.attach("plan.json", "application/json", plan_json.encode(), epoch_ns)
    log.attach("scenario.json", "application/json", scen_json.encode(), epoch_ns)
    log.flush()


def _link_faults(plan: Plan, opts: RunOptions) -> Any:
    if opts.link_faults is None or not opts.link_faults.active:
        return None
    idx = range(plan.n_uavs) if opts.faulty_uavs is None else sorted(opts.faulty_uavs)
    return {i: opts.link_faults for i in idx}


def _start_fleet(plan: Plan, opts: RunOptions) -> Any:
    scen = opts.twin_scenario if opts.twin_scenario is not None else plan.scenario
    lf = _link_faults(plan, opts)
    if opts.twin_process:
        return FleetProcess(
            scen,
            plan.n_uavs,
            opts.base_port,
            opts.speed,
            link_faults=lf,
            fault_seed=opts.fault_seed,
            faults=opts.faults,
        )
    try:
        from uav_twin.twin.fleet import FleetEmulator
    except ImportError as err:  # pragma: no cover - the twin ships with uav-twin
        raise UavTwinError(f"the embedded twin is not available ({err}); use --connect") from None
    fleet = FleetEmulator(
        scen,
        n_uavs=plan.n_uavs,
        base_port=opts.base_port,
        speed=opts.speed,
        bind="127.0.0.1",
        start_paused=True,
        link_faults=lf,
        fault_seed=opts.fault_seed,
        faults=opts.faults,
    )
    fleet.start()
    return fleet


def _waypoints_for(plan: Plan, schedule: np.ndarray) -> tuple:
    """Serving positions per hour for ``schedule`` (re-planned): the plan's own where the number of
    serving UAVs is unchanged, else P2's positions for that many (the plan's ``mapping_waypoints``;
    without them the plan's positions are reused in turn)."""
    out = []
    for t, row in enumerate(schedule):
        m = int((np.asarray(row) == physics.SERVE).sum())
        own = plan.waypoints[t]
        if m == len(own):
            out.append(own)
        elif plan.mapping_waypoints is not None and m < len(plan.mapping_waypoints[t]):
            out.append(tuple(tuple(float(c) for c in pt) for pt in plan.mapping_waypoints[t][m]))
        elif own:
            out.append(tuple(own[k % len(own)] for k in range(m)))
        else:
            s = plan.scenario
            out.append(tuple(home_xy(s, k) for k in range(m)))
    return tuple(out)


class _Watch:
    """Per-message work of the run: log, summary, live checks, Foxglove views."""

    def __init__(
        self, plan: Plan, missions, log: McapLog, clock: _Clock, opts: RunOptions, warnings: list[str]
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
        # faults, silences, deviations (issue 7)
        self.fleet: Any = None  # the embedded twin (unplugs), or None
        self.uploads = 0  # missions uploaded during the day (re-plans, a vehicle that lost its mission)
        self.missions_lost = 0  # a vehicle that came back without the mission it held
        self.silences: list[dict[str, Any]] = []
        self._silent_at = [0.0] * self.N
        self.jobs: dict[int, list[Any]] = {}  # per link: generators yielding transactions, run in turn
        self._job_tx: dict[int, Any] = {}
        self._unplugs = sorted(opts.unplugs, key=lambda u: u[1])
        self.cap = [float(s.battery.capacity_wh)] * self.N  # what each battery holds now (faults)
        self.failed = [False] * self.N
        self._fault_news = False
        self._fault_events: list[tuple[int, float, float]] = []  # (uav, sim s, BATT_WH before)
        self.schedule = plan.schedule_array()  # the schedule being flown (re-planned: changed)
        self.pred = np.asarray(self.summary.pred_batt, dtype=float).copy()  # [T, N] its battery
        self._next_b = 1  # next hour boundary to check the measured state at
        self._reported: str | None = None
        self.forecasts: list[dict[str, Any]] = []
        self.replans: list[dict[str, Any]] = []
        self.planned_outcome: dict[str, Any] | None = None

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
                    {"uav": i, "silent_wall_s": round(gone, 2), "back_at_h": round(self._t_h(t_ns), 4)}
                )
                self.jobs.setdefault(i, []).append(self._job_back(lk, self.silences[-1]))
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
            self._battery_news(i, text)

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
    def _t_h(self, t_ns: int) -> float:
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

    def _battery_news(self, i: int, text: str) -> None:
        """The twin's STATUSTEXTs about its battery: capacity lost, battery failed / empty."""
        import re

        m = re.match(r"Battery capacity dropped to (\d+(?:\.\d+)?) %", text)
        t_f = (self.clock.last[i] - self.clock.epoch_ns) / 1e9
        if m:
            self.cap[i] *= float(m.group(1)) / 100.0
            self._fault_news = True
            self._fault_events.append((i, t_f, self.batt[i]))
        elif text.startswith(("Battery failure", "Battery empty")) and not self.failed[i]:
            self.failed[i] = True
            self._fault_news = True
            self._fault_events.append((i, t_f, self.batt[i]))

    def _run_jobs(self, gs: gcs.GroundStation) -> None:
        """Advance the per-link jobs (generators of transactions; each link runs one at a time)."""
        for i in list(self.jobs):
            tx = self._job_tx.get(i)
            if tx is not None and not tx.done:
                continue
            queue_ = self.jobs[i]
            while queue_:
                try:
                    tx = queue_[0].send(None) if tx is not None else next(queue_[0])
                except StopIteration:
                    queue_.pop(0)
                    tx = None
                    continue
                gs.begin(tx)
                self._job_tx[i] = tx
                break
            else:
                self._job_tx.pop(i, None)
                gs.transactions.pop(i, None)
                del self.jobs[i]

    def _job_back(self, lk: gcs.Link, rec: dict[str, Any]):
        """A vehicle that was silent is back: does it still hold its mission?  Re-upload only if not."""
        i = lk.index
        d = gcs.Download(link=lk)
        yield d
        want = self._flying_mission(i)
        if d.error:
            rec["holds_mission"] = None
            self.event(LOG_WARN, f"uav{i}: back, but its mission could not be read ({d.error})", kind="back")
            return
        if [it.key() for it in d.items] == [it.key() for it in want]:
            rec["holds_mission"] = True
            self.event(
                LOG_INFO,
                f"uav{i}: back, holds its mission ({len(want)} items, at item {self.current[i]}): "
                "not re-uploaded",
            )
            return
        rec["holds_mission"] = False
        self.missions_lost += 1
        self.event(LOG_WARN, f"uav{i}: back without its mission ({len(d.items)} items held): re-uploading")
        yield from self._job_upload(lk, want, start_at=self.current[i])

    def _flying_mission(self, i: int) -> list[MissionItem]:
        """The mission vehicle ``i`` should hold now (re-planned: the tail it was sent)."""
        off = self.summary.seq_offset[i]
        tail = self.summary.missions[i][off:]
        return [dataclasses.replace(it, seq=k, current=1 if k == 0 else 0) for k, it in enumerate(tail)]

    def _job_upload(self, lk: gcs.Link, items: list[MissionItem], start_at: int = 0, on_done=None):
        i = lk.index
        up = None
        for _ in range(max(1, self.opts.upload_attempts)):
            if up is not None:
                lk.retried(f"mission upload repeated from the start ({up.error})")
            up = gcs.Upload(link=lk, items=items)
            yield up
            if up.error is None:
                break
        if up.error is not None:
            self.missions_lost += 1
            self.event(LOG_ERROR, f"uav{i}: mission upload failed: {up.error}", kind="upload")
            return
        self.uploads += 1
        if on_done is not None:
            on_done()
        if items:
            c = gcs.Command(
                link=lk,
                command=gcs.mavlink.MAV_CMD_MISSION_START,
                params=(float(start_at), float(len(items) - 1)),
            )
            yield c
            if c.error:
                self.event(LOG_WARN, f"uav{i}: MISSION_START after the upload: {c.error}", kind="upload")
        self.event(
            LOG_INFO, f"uav{i}: new mission uploaded ({len(items)} items) and started at item {start_at}"
        )

    def _run_unplugs(self, sim: float) -> None:
        while self._unplugs and sim >= self._unplugs[0][1]:
            i, _at, wall_s = self._unplugs.pop(0)
            if self.fleet is None or not hasattr(self.fleet, "unplug"):
                self.event(LOG_WARN, f"uav{i}: cannot unplug: no embedded twin", kind="unplug")
                continue
            self.fleet.unplug(i, wall_s)
            self.event(LOG_INFO, f"uav{i}: link unplugged for {wall_s:g} s of wall time (fault injection)")

    def _check_hours(self, sim: float) -> None:
        """Does the measured state still fit the plan?  Checked when a vehicle reports a battery
        fault (from the measured drop: the state expected at the end of that hour) and at each hour
        boundary b once every UAV's battery at b is measured."""
        T = self.summary.T
        while self._fault_events:
            i, t_f, before = self._fault_events[0]
            ser = self.summary.batt[i]
            if not (ser.t and ser.t[-1] > t_f) and not self.failed[i] and sim < t_f + 600:
                break  # wait for the first battery sample after the fault
            self._fault_events.pop(0)
            h = int(t_f // 3600)
            if not 0 <= h < T - 1:
                continue
            e = self.pred[h].copy()
            drop = (ser.v[-1] - before) if ser.t and math.isfinite(before) else 0.0
            e[i] = 0.0 if self.failed[i] else min(max(e[i] + drop, 0.0), self.cap[i])
            self._fault_news = False
            what = (
                "battery failed" if self.failed[i] else f"capacity now {self.cap[i]:.0f} Wh, {drop:+.1f} Wh"
            )
            self._deviation(h + 1, e, self.schedule[h], f"uav{i} {what} at {t_f / 3600:.2f} h", False)
        while self._next_b < T:
            b = self._next_b
            vals = [ser.at_b[b] for ser in self.summary.batt]
            if (
                not all(math.isfinite(v) or self.silent[k] for k, v in enumerate(vals))
                and sim < b * 3600 + 900
            ):
                return
            self._next_b += 1
            e = np.array([v if math.isfinite(v) else self.pred[b - 1, k] for k, v in enumerate(vals)])
            dev = np.abs(e - self.pred[b - 1]) > BATTERY_TOL_FRAC * self.plan.scenario.battery.capacity_wh
            if dev.any() or self._fault_news:
                self._fault_news = False
                lv = self.summary.levels_at(b, self.schedule[b - 1])
                why = ", ".join(f"uav{k} {e[k] - self.pred[b - 1, k]:+.1f} Wh" for k in np.nonzero(dev)[0])
                self._deviation(
                    b, e, lv, f"battery at {b:02d}:00 off the plan: {why or 'fault reported'}", True
                )

    def _deviation(self, b: int, e: np.ndarray, lv: Any, why: str, underway: bool) -> None:
        """The state at the start of hour ``b`` (measured, or expected from a fault's measured drop)
        does not fit the plan: forecast the rest of the day; with a replanner, re-plan it.

        ``underway``: hour b has begun (a boundary check), so it is flown as planned and the re-plan
        starts at b + 1; else (a fault mid hour b - 1) the re-plan starts at b."""
        from uav_twin.missions.replan import better, forecast

        plan, s = self.plan, self.plan.scenario
        T = self.summary.T
        t_ns = self.clock.now_ns()
        served, total = np.asarray(plan.served_users), np.asarray(plan.total_users)
        cap = np.asarray(self.cap)
        lv = np.asarray(lv, dtype=np.int64)
        fc = forecast(s, self.schedule[b:], served, total, b, e, lv, cap, self.failed)
        rec: dict[str, Any] = {
            "at_h": round(self._t_h(t_ns), 4),
            "state_at_hour": b,
            "trigger": why,
            "underway": underway,
            "state_wh": [_r(v, 3) for v in e],
            "capacity_wh": list(map(_r, cap)),
            "failed": list(self.failed),
            "forecast": fc.to_dict(),
            "breaks": fc.describe(s) if fc.breaks else None,
        }
        self.forecasts.append(rec)
        if self.planned_outcome is None:
            self.planned_outcome = {
                "objective": _r(self.summary.ev.objective),
                "served_users": _r(self.summary.ev.served_users.sum()),
            }
        msg = f"deviation ({why}); the rest of the day from {b:02d}:00 as planned: {fc.describe(s)}"
        if msg != self._reported:
            self._reported = msg
            self.event(LOG_WARN if fc.breaks else LOG_INFO, msg, t_ns, kind="forecast")
        if not underway:
            self.pred[b - 1] = e  # the end of the current hour as now expected
        self.pred[b:] = fc.battery_end_wh  # later deviations: from this forecast (re-planned: replaced)
        r = b + 1 if underway else b  # first hour that may change
        if not fc.breaks or self.opts.replanner is None or r >= T:
            rec["replanned"] = False
            return
        e_r, lv_r = (fc.battery_end_wh[0], fc.schedule[0]) if underway else (e, lv)
        try:
            tail = np.asarray(
                self.opts.replanner(s, served, total, r, e_r, lv_r, cap, self.failed), dtype=np.int64
            )
        except Exception as err:  # a planner failure must not end the day: report it
            self.event(LOG_WARN, f"re-planning from hour {r} failed: {err}", t_ns, kind="replan")
            rec["replanned"] = False
            return
        new = self.schedule.copy()
        new[r:] = tail
        new = np.where(np.asarray(self.failed)[None, :], physics.GROUND, new)
        new[:r] = self.schedule[:r]
        fc_new = forecast(s, new[b:], served, total, b, e, lv, cap, self.failed)
        rec["replan_forecast"] = fc_new.to_dict()
        if not better(fc_new, fc):
            rec["replanned"] = False
            self.event(
                LOG_WARN, f"re-plan from hour {r}: no better schedule found; flying on", t_ns, kind="replan"
            )
            return
        rec["replanned"] = True
        rec["replan_breaks"] = fc_new.describe(s) if fc_new.breaks else None
        self._adopt(r, b, new, fc_new, t_ns)

    def _adopt(self, r: int, b: int, new: np.ndarray, fc_new: Any, t_ns: int) -> None:
        """Fly ``new`` from hour r on (``fc_new``: its forecast from hour b): new missions to the UAVs
        whose part changed.  A new mission holds the items of hours >= r - 1 (those of the hour under
        way are flown again from where the UAV is: a NAV_DELAY whose time has passed goes on at once),
        so the upload, which restarts the mission at item 0, never cuts a move short."""
        b0 = max(r - 1, 0)
        plan = self.plan
        newplan = dataclasses.replace(
            plan,
            schedule=tuple(tuple(int(v) for v in row) for row in new),
            waypoints=_waypoints_for(plan, new),
        )
        missions = plan_missions(newplan)
        changed = []
        for i in range(self.N):
            if self.failed[i]:
                continue  # its battery failed: the twin lands it; nothing to fly
            tail = [it for it in missions[i] if it.hour >= b0]
            old = [it for it in self.summary.missions[i] if it.hour >= b0]
            if [it.key() for it in tail] == [it.key() for it in old]:
                continue
            changed.append(i)
            # items of the hour under way are flown again now: not late
            tail = [dataclasses.replace(it, expect_s=math.inf) if it.hour < r else it for it in tail]
            items = [dataclasses.replace(it, seq=k, current=1 if k == 0 else 0) for k, it in enumerate(tail)]

            def done(i: int = i, tail: list[MissionItem] = tail) -> None:
                self.summary.replace_tail(i, b0, self.summary.missions[i], tail)

            self.jobs.setdefault(i, []).append(self._job_upload(self._links[i], items, 0, on_done=done))
        pred = self.pred.copy()
        pred[b:] = fc_new.battery_end_wh
        self.schedule = new
        self.pred = pred
        self.summary.replace_schedule(new, pred)
        self.summary.replanned_from = r
        self.replans.append(
            {
                "at_h": round(self._t_h(t_ns), 4),
                "from_hour": r,
                "uavs_uploaded": changed,
                "schedule": new[r:].tolist(),
                "forecast": fc_new.to_dict(),
            }
        )
        self.event(
            LOG_WARN,
            f"re-planned hours {r}-{self.summary.T - 1} from the measured state: new missions for "
            f"{', '.join(f'uav{i}' for i in changed) or 'no UAV'}; forecast objective {fc_new.objective:.1f}"
            f" (served {fc_new.served_users.sum():.1f}): {fc_new.describe(plan.scenario)}",
            t_ns,
            kind="replan",
        )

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
        self._links = gs.links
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
                    self._run_jobs(gs)
                # the day's time: the slowest vehicle that still talks (a silent one must not hold the
                # others: it is reported, and picked up again when it comes back)
                live = [t for t, quiet in zip(self.clock.last, self.silent, strict=True) if not quiet]
                sim = ((min(live) if live else self.clock.now_ns()) - self.clock.epoch_ns) / 1e9
                self._run_unplugs(sim)
                self._check_hours(sim)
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


# --------------------------------------------------------------------------- demo plans
def demo_plan(
    schedule: Any,
    *,
    spread_m: float = 150.0,
    users: int = 100,
    date: str | None = None,
    **scenario_fields: Any,
) -> Plan:
    """A small synthetic plan (tests, demos): ``schedule`` [T][N], P2 waypoints within ``spread_m``
    of the homes, ``users`` per hour served in proportion to the serving UAVs."""
    from uav_twin.missions.plan import make_plan
    from uav_twin.twin.mapping import ServiceMap
    from uav_twin.twin.scenario import Scenario

    sched = np.asarray(schedule, dtype=np.int64)
    T, N = sched.shape
    fields: dict[str, Any] = {"fleet.n_uavs": N, "fleet.n_hours": T, "users.per_hour": (users,) * T}
    if date:
        fields["site.date"] = date
    fields.update(scenario_fields)
    sc = Scenario().override(**fields)
    served = [
        [min(float(users), users * m / max(1, N) * 1.2) if m else 0.0 for m in range(N + 1)] for _ in range(T)
    ]
    wps = []
    for t in range(T):
        hour = []
        for m in range(N + 1):
            ang = [2 * math.pi * (k + 0.37 * t) / max(m, 1) for k in range(m)]
            hour.append(
                tuple(
                    (round(spread_m * math.cos(a) + 10.0 * k, 3), round(spread_m * math.sin(a), 3))
                    for k, a in enumerate(ang)
                )
            )
        wps.append(tuple(hour))
    mapping = ServiceMap(
        total_users=(users,) * T, served_users=tuple(map(tuple, served)), waypoints=tuple(wps)
    )
    return make_plan(sc, mapping, sched, generator={"policy": "demo"})


# --------------------------------------------------------------------------- the twin in a process
def _fleet_child() -> None:
    """Child process (``python -c``): run a FleetEmulator; commands come as lines on stdin.

    First line: JSON ``{"scenario", "n", "base_port", "speed"}`` (and optionally ``link_faults``
    ``{index: LinkFaults fields}``, ``fault_seed``, ``faults`` ``[[uav, at_s, kind, value]]``).  Then
    ``limit T`` (sim s, or ``none``), ``resume``, ``mute``, ``stats``, ``unplug I WALL_S``,
    ``fault I KIND VALUE [AT_S]``, ``stop``.  Answers are JSON lines on stdout.
    """
    import signal

    from uav_twin.twin.fleet import FleetEmulator
    from uav_twin.twin.scenario import Scenario

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the executor's: it lands the UAVs, then stops us

    def say(obj: Any) -> None:
        sys.stdout.write(json.dumps(obj) + "\n")
        sys.stdout.flush()

    from uav_twin.twin.faults import VehicleFault
    from uav_twin.twin.netem import LinkFaults

    cfg = json.loads(sys.stdin.readline())
    try:
        fleet = FleetEmulator(
            Scenario.from_dict(cfg["scenario"]),
            n_uavs=cfg["n"],
            base_port=cfg["base_port"],
            speed=cfg["speed"],
            bind="127.0.0.1",
            start_paused=True,
            link_faults={int(i): LinkFaults(**f) for i, f in (cfg.get("link_faults") or {}).items()},
            fault_seed=int(cfg.get("fault_seed", 0)),
            faults=[VehicleFault(*f) for f in cfg.get("faults", ())],
        )
        fleet.start()
    except UavTwinError as err:
        say({"error": str(err)})
        return
    say({"ready": fleet.clock.epoch_unix})
    try:
        for line in sys.stdin:
            cmd, _, arg = line.strip().partition(" ")
            if cmd == "limit":
                fleet.clock.set_limit(None if arg == "none" else float(arg))
            elif cmd == "resume":
                fleet.clock.resume()
            elif cmd == "mute":
                fleet.set_muted(True)
                say({"ok": True})
            elif cmd == "stats":
                say(fleet.stats())
            elif cmd == "unplug":  # unplug I WALL_S
                i, wall_s = arg.split()
                fleet.unplug(int(i), float(wall_s))
            elif cmd == "fault":  # fault I KIND VALUE [AT_S]
                a = arg.split()
                fleet.schedule_fault(int(a[0]), a[1], float(a[2]), float(a[3]) if len(a) > 3 else None)
            elif cmd == "stop":
                break
    except (KeyboardInterrupt, OSError, ValueError):
        pass
    finally:
        fleet.stop()


class _ClockProxy:
    """The parts of the twin's clock the executor uses, across the process boundary."""

    def __init__(self, proc: FleetProcess, speed: float | None, epoch_unix: float):
        self.is_max = speed is None
        self.epoch_unix = epoch_unix
        self._proc = proc
        self._sent: float | None = None
        self.paused = True

    def now(self) -> float:
        return 0.0  # used only before the first SYSTEM_TIME (the paused 00:00)

    def set_limit(self, sim_t: float | None) -> None:
        if sim_t != self._sent:  # the executor moves it in 10 s steps: a line per step
            self._sent = sim_t
            self._proc.send("limit none" if sim_t is None else f"limit {sim_t:.3f}")

    def resume(self) -> None:
        self.paused = False
        self._proc.send("resume")


class FleetProcess:
    """:class:`twin.fleet.FleetEmulator` in a child process, with the calls the executor makes:
    ``clock.set_limit``, ``clock.resume``, ``set_muted``, ``stats``, ``stop``.  The twin and the
    executor then each have a core (and a GIL) of their own."""

    def __init__(
        self,
        scenario: Any,
        n: int,
        base_port: int,
        speed: float | None,
        timeout_s: float = 60.0,
        link_faults: dict[int, Any] | None = None,
        fault_seed: int = 0,
        faults: list[Any] = (),
    ):
        import dataclasses
        import subprocess

        code = "from uav_twin.missions.executor import _fleet_child; _fleet_child()"
        self._p = subprocess.Popen(
            [sys.executable, "-c", code],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        cfg = {
            "scenario": scenario.to_dict(),
            "n": n,
            "base_port": base_port,
            "speed": speed,
            "link_faults": {str(i): dataclasses.asdict(f) for i, f in (link_faults or {}).items()},
            "fault_seed": fault_seed,
            "faults": [[f.uav, f.at_s, f.kind, f.value] for f in faults],
        }
        self.send(json.dumps(cfg))
        first = self._answer(timeout_s)
        if "error" in first:
            self.stop()
            raise UavTwinError(first["error"])
        self.clock = _ClockProxy(self, speed, first["ready"])

    def send(self, line: str) -> None:
        with contextlib.suppress(OSError, ValueError):
            self._p.stdin.write(line + "\n")
            self._p.stdin.flush()

    def _answer(self, timeout_s: float) -> dict[str, Any]:
        import select as _select

        ready, _, _ = _select.select([self._p.stdout], [], [], timeout_s)
        line = self._p.stdout.readline() if ready else ""
        if not line:
            self.stop()
            raise UavTwinError("the embedded twin did not start (or stopped); run with --connect to see why")
        return json.loads(line)

    def set_muted(self, muted: bool) -> None:
        if muted:
            self.send("mute")
            self._answer(10.0)

    def stats(self) -> dict[str, float]:
        self.send("stats")
        return self._answer(10.0)

    def unplug(self, i: int, wall_s: float) -> None:
        """Vehicle ``i``'s link silent both ways for ``wall_s`` wall seconds (FleetEmulator.unplug)."""
        self.send(f"unplug {int(i)} {float(wall_s)!r}")

    def schedule_fault(self, i: int, kind: str, value: float = 0.0, at_s: float | None = None) -> None:
        self.send(f"fault {int(i)} {kind} {float(value)!r}" + ("" if at_s is None else f" {float(at_s)!r}"))

    def stop(self) -> None:
        import subprocess

        if self._p.poll() is None:
            self.send("stop")
            try:
                self._p.wait(10.0)
            except subprocess.TimeoutExpired:
                self._p.kill()
                self._p.wait(5.0)
        for f in (self._p.stdin, self._p.stdout):
            with contextlib.suppress(OSError, ValueError):
                f.close()
