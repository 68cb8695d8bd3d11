"""The day's summary: measured against predicted, from telemetry alone.

:class:`DaySummary` is fed the exact fields of every message of :data:`SUMMARY_INPUTS` that goes
into the log, live by the executor and from the log by ``uav-twin replay``, so both compute the same
document (:meth:`DaySummary.result`); :func:`format_summary` prints it as a table."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from uav_twin.missions import gcs
from uav_twin.missions.dialects import plan_missions
from uav_twin.missions.items import COMMAND_NAMES, HOME, MAV_CMD_NAV_LAND, MissionItem, level_of_alt
from uav_twin.missions.plan import Plan
from uav_twin.twin.model import physics
from uav_twin.twin.model.evaluate import hour_objective, min_serving

SUMMARY_FORMAT = "uav-twin.summary/1"
#: MAVLink messages the summary reads (live and in replay)
SUMMARY_INPUTS = (
    "NAMED_VALUE_FLOAT",
    "GLOBAL_POSITION_INT",
    "MISSION_ITEM_REACHED",
    "BATTERY_STATUS",
    "MISSION_CURRENT",  # items whose MISSION_ITEM_REACHED was lost on a lossy link
    "EXTENDED_SYS_STATE",  # a landing that sends no MISSION_ITEM_REACHED (ArduCopter's last NAV_LAND)
    "TWIN_BATTERY",  # the executor's energy shadow of a vehicle that reports no battery energy
)
#: the log topic of the energy shadow (``/uav<i>/twin/battery``): BATT_WH, E_HARV, E_USED as the twin's
SHADOW_TOPIC = "twin/battery"
BATTERY_TOL_FRAC = 0.01  # deviation warning: 1 % of capacity
LATE_TOL_S = 60.0  # an item reached more than this after its expected time is late (sim s)
MAX_GAP_S = 120.0  # telemetry gap (sim s) across an hour boundary beyond which that boundary is not observed
LOG_INFO, LOG_WARN, LOG_ERROR = 2, 3, 4


def day_epoch_ns(plan: Plan) -> int:
    """Unix time (ns) of the plan's hour 0: 00:00 local time of ``site.date`` in ``site.timezone``."""
    from uav_twin.twin.model.solar import site_midnight_unix

    site = plan.scenario.site
    return round(site_midnight_unix(site.date, site.timezone)) * 1_000_000_000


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

    def __init__(
        self, plan: Plan, missions: list[list[MissionItem]] | None = None, end_s: float | None = None
    ):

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
        self.current = [0] * N  # the furthest current item of each mission (index into self.missions)
        self.replanned_from: int | None = None
        self.end_s = float(T * physics.SECONDS_PER_HOUR if end_s is None else end_s)  # the flown window's end

    def replace_tail(self, uav: int, hour: int, items: list[MissionItem], tail: list[MissionItem]) -> None:
        """UAV ``uav`` now flies ``tail`` (its new mission, hours >= ``hour``): the summary checks the
        items of the old mission before ``hour`` and then the new ones."""
        keep = [it for it in self.missions[uav] if it.hour < hour]
        self.missions[uav] = keep + list(tail)
        self.seq_offset[uav] = len(keep)
        self.current[uav] = len(keep)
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
        if name == "TWIN_BATTERY":
            for b in self.batt[uav].add(t, d["battery_wh"]):
                events += self._check_battery(uav, b)
            self.harv[uav].add(t, d["harvest_wh"])
            self.used[uav].add(t, d["used_wh"])
        elif name == "NAMED_VALUE_FLOAT":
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
            items = self.missions[uav]
            upto = d["seq"] + off  # items before the current one are done
            if d.get("mission_state") == gcs.mavlink.MISSION_STATE_COMPLETE:
                upto = len(items)
            # the furthest: a vehicle that restarts its mission after the last landing (ArduCopter) did
            # not undo its day
            self.current[uav] = max(self.current[uav], min(upto, len(items) - 1))
            for k in range(off, min(upto, len(items))):
                self._infer(uav, k, t)
        elif name == "EXTENDED_SYS_STATE":
            k = self.current[uav]
            items = self.missions[uav]
            on_ground = d["landed_state"] == gcs.mavlink.MAV_LANDED_STATE_ON_GROUND
            if on_ground and 0 <= k < len(items) and items[k].command == MAV_CMD_NAV_LAND:
                self._infer(uav, k, t)  # on the ground at its landing: the landing is done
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

    def _infer(self, uav: int, k: int, t: float) -> None:
        """Item ``k`` of ``uav``'s mission is known done at ``t`` without its MISSION_ITEM_REACHED."""
        if k not in self.reached[uav] and self.missions[uav][k].kind != HOME:
            self.reached[uav][k] = t
            self.inferred[uav] += 1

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
                    "served_users": rounded(served[h]),
                    "served_users_planned": rounded(ev.served_users[h]),
                    "total_users": rounded(total[h]),
                    "service_rate": rounded(served[h] / total[h] if total[h] > 0 else 1.0),
                    "service_ok": bool(served[h] >= s.service.p_min * total[h] - 1e-9),
                    "harvest_wh": rounded(np.nansum(harv[h])),
                    "harvest_wh_predicted": rounded(ev.harvest_wh[h].sum()),
                    "consumption_wh": rounded(np.nansum(used[h])),
                    "consumption_wh_predicted": rounded(ev.consumption_wh[h].sum()),
                    "sustainable": bool(np.all(batt[h] >= e_min[h] - BATTERY_TOL_FRAC * self.cap)),
                    "battery_wh": [rounded(v) for v in batt[h]],
                    "battery_wh_predicted": [rounded(v) for v in pred[h]],
                    "max_battery_dev_wh": rounded(
                        np.nanmax(np.abs(dev)) if not np.isnan(dev).all() else math.nan
                    ),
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
            flown = [k for k, it in enumerate(items) if it.kind != HOME]
            uavs.append(
                {
                    "uav": i,
                    "battery_end_wh": rounded(batt[-1, i]),
                    "battery_end_wh_predicted": rounded(pred[-1, i]),
                    "max_battery_dev_wh": rounded(
                        np.nanmax(np.abs(dev)) if not np.isnan(dev).all() else math.nan
                    ),
                    "max_battery_dev_pct": rounded(
                        np.nanmax(np.abs(dev)) / self.cap * 100 if not np.isnan(dev).all() else math.nan
                    ),
                    "within_1pct": bool(
                        not np.isnan(dev[seen[:, i]]).any()
                        and np.all(np.abs(dev[seen[:, i]]) <= BATTERY_TOL_FRAC * self.cap)
                    ),
                    "harvest_wh": rounded(np.nansum(harv[:, i])),
                    "harvest_wh_predicted": rounded(ev.harvest_wh[:, i].sum()),
                    "consumption_wh": rounded(np.nansum(used[:, i])),
                    "consumption_wh_predicted": rounded(ev.consumption_wh[:, i].sum()),
                    "items": len(flown),
                    "items_reached": sum(1 for k in flown if k in self.reached[i]),
                    # items due while the log was watching (all of them, unless it attached mid-day)
                    "items_missed": sum(
                        1
                        for k in flown
                        if t_first <= items[k].expect_s <= self.end_s and k not in self.reached[i]
                    ),
                    "items_late": len(self.late[i]),
                    "items_inferred": self.inferred[i],
                    # flown against planned timing: [item of the day, hour, expected s, reached s]
                    "timing": [
                        [k, items[k].hour, rounded(items[k].expect_s, 2), rounded(self.reached[i][k], 2)]
                        for k in flown
                        if k in self.reached[i] and math.isfinite(items[k].expect_s)
                    ],
                    "hours_off_level": int((levels[seen[:, i], i] != sched[seen[:, i], i]).sum()),
                    "hours_unobserved": int((observed & ~seen[:, i]).sum()),
                    "lowest_level_alt_m": rounded(min(heights)),
                }
            )
        tot_h = float(np.nansum(harv))
        tot_u = float(np.nansum(used))
        totals = {
            "served_users": rounded(served.sum()),
            "served_users_predicted": rounded(ev.served_users.sum()),
            "harvest_wh": rounded(tot_h),
            "harvest_wh_predicted": rounded(ev.harvest_wh.sum()),
            "consumption_wh": rounded(tot_u),
            "consumption_wh_predicted": rounded(ev.consumption_wh.sum()),
            "objective": rounded(hour_objective(s, served.sum(), tot_h, tot_u)),
            "objective_predicted": rounded(ev.objective),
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
            "days": day_records(s, hours),
            "hours": hours,
            "uavs": uavs,
        }


def day_records(scenario: Any, hours: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per day of the horizon (hours 24 d .. 24 d + 23, ``site.date`` + d): measured against predicted,
    from the hour records; ``battery_wh`` is each UAV's battery at the day's last hour end (midnight)."""
    import datetime as dt

    date0 = dt.date.fromisoformat(scenario.site.date)
    out = []
    for d in range(-(-len(hours) // 24)):
        hs = hours[24 * d : 24 * (d + 1)]
        seen = [h for h in hs if h["observed"]]

        def total(key: str, hs: list[dict[str, Any]] = hs) -> float:
            return float(sum(h[key] or 0.0 for h in hs))

        served, harv, used = total("served_users"), total("harvest_wh"), total("consumption_wh")
        keys = ("served_users_planned", "harvest_wh_predicted", "consumption_wh_predicted")
        pred = tuple(total(k) for k in keys)
        last = hs[-1]
        dev = [
            abs(a - b) for a, b in zip(last["battery_wh"], last["battery_wh_predicted"], strict=True)
            if a is not None and b is not None
        ]  # fmt: skip
        out.append(
            {
                "day": d,
                "date": (date0 + dt.timedelta(days=d)).isoformat(),
                "hours": [hs[0]["hour"], hs[-1]["hour"]],
                "objective": rounded(hour_objective(scenario, served, harv, used)),
                "objective_predicted": rounded(hour_objective(scenario, *pred)),
                "served_users": rounded(served),
                "served_users_predicted": rounded(pred[0]),
                "service_ok_hours": sum(h["service_ok"] for h in seen),
                "sustainable_hours": sum(h["sustainable"] for h in seen),
                "hours_observed": len(seen),
                "battery_wh": last["battery_wh"],
                "battery_wh_predicted": last["battery_wh_predicted"],
                "max_battery_dev_wh": rounded(max(dev)) if dev else None,
            }
        )
    return out


def rounded(v: Any, nd: int = 4) -> float | None:
    """``v`` rounded to ``nd`` digits, or None when it is not finite (strict JSON)."""
    v = float(v)
    return None if not math.isfinite(v) else round(v, nd)


def format_summary(summary: dict[str, Any]) -> str:
    """The printed table: per hour, per UAV, totals."""
    lines = []
    days = summary.get("days") or []
    if len(days) > 1:  # several days: one row per day (the hours are in summary.json)
        lines.append(
            "day  date         objective (pred)      served (pred)   ok   sust  midnight Wh  max|dB| Wh"
        )
        for d in days:
            bw = [v for v in d["battery_wh"] if v is not None] or [math.nan]
            lines.append(
                f"{d['day']:>3}  {d['date']}  {_f(d['objective'], 1):>9}"
                f" ({_f(d['objective_predicted'], 1):>8})"
                f"  {_f(d['served_users'], 0):>6} ({_f(d['served_users_predicted'], 0):>6})"
                f"  {d['service_ok_hours']:>2}/{d['hours_observed']:<2} {d['sustainable_hours']:>2}"
                f"  {min(bw):>5.0f}-{max(bw):<5.0f}  {_f(d['max_battery_dev_wh'], 2):>8}"
            )
    else:
        lines.append(
            "hour  serving(min)  served/total   rate   ok  harvest Wh (pred)   used Wh (pred)   max|dB| Wh"
        )
    for h in [] if len(days) > 1 else summary["hours"]:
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
