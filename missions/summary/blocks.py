"""The summary document of a fed :class:`missions.summary.DaySummary` (:func:`summary_document`), one
function per block: the measured hour ends (:func:`measure`), the hours, the UAVs, the totals, the
days.  Energies in Wh, times in sim s since hour 0; values that are not finite are null."""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from uav_twin.missions.items import HOME, MissionItem, level_of_alt
from uav_twin.missions.plan import Plan
from uav_twin.missions.summary.judge import max_abs, service_ok, sustainable, within_tol
from uav_twin.missions.summary.schema import SUMMARY_FORMAT, rounded
from uav_twin.missions.summary.series import HourSeries
from uav_twin.twin.model import physics
from uav_twin.twin.model.evaluate import hour_objective, min_serving


class DayView(Protocol):
    """What the document reads of a fed day (:class:`missions.summary.DaySummary`)."""

    plan: Plan
    T: int
    N: int
    cap: float  # battery capacity, Wh
    schedule: np.ndarray  # [T, N] the levels each hour is checked against
    pred_batt: np.ndarray  # [T, N] predicted battery at each hour's end, Wh
    ev: Any  # the plan's evaluation (twin.model.evaluate)
    alt: list[HourSeries]
    harv: list[HourSeries]
    used: list[HourSeries]
    missions: list[list[MissionItem]]
    reached: list[dict[int, float]]
    late: list[list[int]]
    inferred: list[int]
    end_s: float
    first_hour: int  # the flown window's first hour (0: the whole day)

    def battery_series(self, uav: int) -> HourSeries: ...

    def energy_wh(self, uav: int) -> tuple[float, float]: ...


def judged_hours(day: DayView) -> np.ndarray:
    """The hours the summary judges: the flown window's, from ``first_hour`` to the hour ``end_s`` (sim
    s) falls in."""
    last = min(day.T, max(day.first_hour + 1, math.ceil(day.end_s / physics.SECONDS_PER_HOUR - 1e-9)))
    return np.arange(day.first_hour, last)


@dataclass(frozen=True)
class Measured:
    """The day at its hour ends as telemetry shows it ([T, N] per UAV, [T] per hour)."""

    levels: np.ndarray  # level at each hour's end (-1: unknown or between levels)
    batt: np.ndarray  # battery at each hour's end, Wh
    harv: np.ndarray  # harvested during each hour, Wh
    used: np.ndarray  # used during each hour, Wh
    observed: np.ndarray  # [T] hours whose end was seen
    seen: np.ndarray  # that UAV's hour end was seen (not inside a silent link)
    n_serving: np.ndarray  # [T] UAVs at the serving level at each hour's end
    served: np.ndarray  # [T] users served (the plan's P2 mapping for that many UAVs)


def summary_document(day: DayView) -> dict[str, Any]:
    """The summary document (format :data:`SUMMARY_FORMAT`): plan, totals, days, hours, UAVs."""
    plan = day.plan
    m = measure(day)
    hours = hour_records(day, m)
    uavs = uav_records(day, m)
    doc = {
        "format": SUMMARY_FORMAT,
        "plan": {"generator": plan.generator, "created": plan.created, "n_uavs": day.N, "n_hours": day.T},
        "totals": totals_block(day, m, hours, uavs),
        "days": day_records(plan.scenario, hours),
        "hours": hours,
        "uavs": uavs,
        "energy": energy_block(day),
    }
    if day.first_hour:
        doc["window_start"] = window_start_block(day, m)
    return doc


def window_start_block(day: DayView, m: Measured) -> dict[str, Any]:
    """A window's start (``first_hour``:00, the end of the hour before it): each UAV's level and
    battery as measured and as planned."""
    h = day.first_hour - 1
    return {
        "hour": day.first_hour,
        "levels": [int(v) for v in m.levels[h]],
        "levels_planned": [int(v) for v in day.schedule[h]],
        "battery_wh": [rounded(v) for v in m.batt[h]],
        "battery_wh_predicted": [rounded(v) for v in day.pred_batt[h]],
    }


def energy_block(day: DayView) -> dict[str, Any]:
    """Per UAV over the flown window: ``vehicle_wh`` the consumption the vehicle measured (null where it
    reports none), ``model_wh`` the energy model's over the same trajectory, ``off_pct`` how far the
    vehicle's is off the model's (% of the model's); the fleet's totals where every UAV has both."""
    rows = []
    for i in range(day.N):
        v, m = day.energy_wh(i)
        off = (v - m) / m * 100.0 if m > 0 else math.nan
        rows.append(
            {"uav": i, "vehicle_wh": rounded(v, 3), "model_wh": rounded(m, 3), "off_pct": rounded(off, 2)}
        )
    vs = [r["vehicle_wh"] for r in rows]
    ms = [r["model_wh"] for r in rows]
    return {
        "vehicle_wh": None if None in vs else rounded(sum(vs), 3),
        "model_wh": None if None in ms else rounded(sum(ms), 3),
        "uavs": rows,
    }


# --------------------------------------------------------------------------- the measured hour ends
def measure(day: DayView) -> Measured:
    """Levels, batteries and energies at the hour ends, which of them were seen, and the service."""
    levels, batt, harv, used = _hour_ends(day)
    observed = ~np.isnan(batt).all(axis=1) | (levels >= 0).any(axis=1)  # hours whose end was seen
    n_srv = (levels == physics.SERVE).sum(axis=1)
    served_map = np.asarray(day.plan.served_users)
    served = served_map[np.arange(day.T), np.minimum(n_srv, served_map.shape[1] - 1)]
    return Measured(levels, batt, harv, used, observed, _seen(day, observed), n_srv, served)


def _hour_ends(day: DayView) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """[T, N] level and battery at each hour's end, harvest and consumption during each hour."""
    T, N = day.T, day.N
    s = day.plan.scenario
    levels = np.full((T, N), -1, dtype=int)
    batt = np.full((T, N), np.nan)
    harv = np.full((T, N), np.nan)
    used = np.full((T, N), np.nan)
    for i in range(N):
        bs = day.battery_series(i)
        for h in range(T):
            levels[h, i] = level_of_alt(s, day.alt[i].at_b[h + 1])
            batt[h, i] = bs.at_b[h + 1]
            if day.harv[i].t:
                harv[h, i] = day.harv[i].at_b[h + 1] - day.harv[i].at_b[h]
            if day.used[i].t:
                used[h, i] = day.used[i].at_b[h + 1] - day.used[i].at_b[h]
    start_b = np.array([day.battery_series(i).at_b[0] for i in range(N)])
    if np.isnan(used).all() and not np.isnan(batt).all():
        # no counters: consumption from the battery balance (exact when nothing spills at capacity)
        prev = np.vstack([start_b[None, :], batt[:-1]])
        harv = np.where(np.isnan(harv), 0.0, harv)
        used = harv - (batt - prev)
    return levels, batt, harv, used


def _seen(day: DayView, observed: np.ndarray) -> np.ndarray:
    """[T, N] that UAV's hour end was seen: the hour observed, its altitude known and not inside a
    telemetry gap."""
    T, N = day.T, day.N
    alts = np.array([[day.alt[i].at_b[h + 1] for i in range(N)] for h in range(T)]).reshape(T, N)
    gap = np.array([[h + 1 in day.alt[i].gaps for i in range(N)] for h in range(T)]).reshape(T, N)
    return observed[:, None] & ~np.isnan(alts) & ~gap


# --------------------------------------------------------------------------- the blocks
def hour_records(day: DayView, m: Measured) -> list[dict[str, Any]]:
    """Per hour: serving UAVs, users served, the service floor, energies, sustainability, batteries
    and levels, measured against planned."""
    plan, s = day.plan, day.plan.scenario
    total = np.asarray(plan.total_users)
    mins = min_serving(plan.served_users, plan.total_users, s.service.p_min)
    e_min = physics.e_min(s, day.schedule)
    return [_hour_record(day, m, int(h), total[h], mins[h], e_min[h]) for h in judged_hours(day)]


def _hour_record(day: DayView, m: Measured, h: int, total: Any, n_min: Any, e_min: Any) -> dict[str, Any]:
    """Hour ``h``'s record: ``total`` users, ``n_min`` UAVs needed for the floor, ``e_min`` [N] Wh."""
    sched, pred, ev = day.schedule, day.pred_batt, day.ev
    served = m.served[h]
    return {
        "hour": h,
        "observed": bool(m.observed[h]),
        "n_serving": int(m.n_serving[h]),
        "n_serving_planned": int((sched[h] == physics.SERVE).sum()),
        "min_serving": int(n_min),
        "served_users": rounded(served),
        "served_users_planned": rounded(ev.served_users[h]),
        "total_users": rounded(total),
        "service_rate": rounded(served / total if total > 0 else 1.0),
        "service_ok": service_ok(served, total, day.plan.scenario.service.p_min),
        "harvest_wh": rounded(np.nansum(m.harv[h])),
        "harvest_wh_predicted": rounded(ev.harvest_wh[h].sum()),
        "consumption_wh": rounded(np.nansum(m.used[h])),
        "consumption_wh_predicted": rounded(ev.consumption_wh[h].sum()),
        "sustainable": sustainable(m.batt[h], e_min, day.cap),
        "battery_wh": [rounded(v) for v in m.batt[h]],
        "battery_wh_predicted": [rounded(v) for v in pred[h]],
        "max_battery_dev_wh": rounded(max_abs(m.batt[h] - pred[h])),
        "levels": [int(v) for v in m.levels[h]],
        "levels_planned": [int(v) for v in sched[h]],
    }


def uav_records(day: DayView, m: Measured) -> list[dict[str, Any]]:
    """Per UAV: battery and energies against the plan, the items of its mission, hours off level."""
    firsts = [ser.t[0] for ser in day.alt if ser.t]
    t_first = min(firsts) - 60.0 if firsts else math.inf  # an item reached just before the first sample
    return [
        {"uav": i, **_uav_energy(day, m, i), **_uav_items(day, i, t_first), **_uav_levels(day, m, i)}
        for i in range(day.N)
    ]


def _uav_energy(day: DayView, m: Measured, i: int) -> dict[str, Any]:
    """UAV ``i``'s battery at the window's end and its largest deviation from the plan, harvest and
    consumption over the window's hours."""
    pred, ev, j = day.pred_batt, day.ev, judged_hours(day)
    dev = m.batt[j, i] - pred[j, i]
    return {
        "battery_end_wh": rounded(m.batt[j[-1], i]),
        "battery_end_wh_predicted": rounded(pred[j[-1], i]),
        "max_battery_dev_wh": rounded(max_abs(dev)),
        "max_battery_dev_pct": rounded(max_abs(dev) / day.cap * 100),
        "within_1pct": within_tol(dev[m.seen[j, i]], day.cap),
        "harvest_wh": rounded(np.nansum(m.harv[j, i])),
        "harvest_wh_predicted": rounded(ev.harvest_wh[j, i].sum()),
        "consumption_wh": rounded(np.nansum(m.used[j, i])),
        "consumption_wh_predicted": rounded(ev.consumption_wh[j, i].sum()),
    }


def _uav_items(day: DayView, i: int, t_first: float) -> dict[str, Any]:
    """UAV ``i``'s items (not its home): reached, missed while the log was watching (from ``t_first``,
    sim s, to the window's end), late, inferred, and their timing."""
    items, reached = day.missions[i], day.reached[i]
    flown = [k for k, it in enumerate(items) if it.kind != HOME]
    return {
        "items": len(flown),
        "items_reached": sum(1 for k in flown if k in reached),
        # items due while the log was watching (all of them, unless it attached mid-day)
        "items_missed": sum(
            1 for k in flown if t_first <= items[k].expect_s <= day.end_s and k not in reached
        ),
        "items_late": len(day.late[i]),
        "items_inferred": day.inferred[i],
        # flown against planned timing: [item of the day, hour, expected s, reached s]
        "timing": [
            [k, items[k].hour, rounded(items[k].expect_s, 2), rounded(reached[k], 2)]
            for k in flown
            if k in reached and math.isfinite(items[k].expect_s)
        ],
    }


def _uav_levels(day: DayView, m: Measured, i: int) -> dict[str, Any]:
    """UAV ``i``'s hours off its scheduled level and hours unobserved (of the window's hours seen)."""
    j = judged_hours(day)
    seen = m.seen[j, i]
    return {
        "hours_off_level": int((m.levels[j, i][seen] != day.schedule[j, i][seen]).sum()),
        "hours_unobserved": int((m.observed[j] & ~seen).sum()),
        "lowest_level_alt_m": rounded(min(day.plan.scenario.heights)),
    }


def totals_block(
    day: DayView, m: Measured, hours: list[dict[str, Any]], uavs: list[dict[str, Any]]
) -> dict[str, Any]:
    """The window's totals (the whole day's, flown from 00:00): served users, energies and the
    objective against the plan's over the same hours, and the checks."""
    j = judged_hours(day)
    ev, seen, sched, obs = day.ev, m.seen[j], day.schedule[j], m.observed[j]
    tot_h = float(np.nansum(m.harv[j]))
    tot_u = float(np.nansum(m.used[j]))
    pred = (ev.served_users[j].sum(), ev.harvest_wh[j].sum(), ev.consumption_wh[j].sum())
    whole = len(j) == day.T
    levels = m.levels[j]
    # a window's start (first_hour:00, the end of the hour before it) is where the plan has the UAVs
    h0 = day.first_hour - 1
    start_seen = m.seen[h0] if day.first_hour else np.zeros(day.N, dtype=bool)
    start_ok = (
        bool((m.levels[h0][start_seen] == day.schedule[h0][start_seen]).all()) if day.first_hour else True
    )
    followed = (obs.any() or start_seen.any()) and (levels[seen] == sched[seen]).all() and start_ok
    return {
        "served_users": rounded(m.served[j].sum()),
        "served_users_predicted": rounded(pred[0]),
        "harvest_wh": rounded(tot_h),
        "harvest_wh_predicted": rounded(pred[1]),
        "consumption_wh": rounded(tot_u),
        "consumption_wh_predicted": rounded(pred[2]),
        "objective": rounded(hour_objective(day.plan.scenario, m.served[j].sum(), tot_h, tot_u)),
        "objective_predicted": rounded(ev.objective if whole else hour_objective(day.plan.scenario, *pred)),
        "service_ok_hours": int(sum(h["service_ok"] for h in hours if h["observed"])),
        "sustainable_hours": int(sum(h["sustainable"] for h in hours if h["observed"])),
        "hours": len(j),
        "schedule_followed": bool(followed),
        "uav_hours_unobserved": int((obs[:, None] & ~seen).sum()),  # a silent link at the hour end
        "hours_observed": int(obs.sum()),
        "battery_within_1pct": bool(all(u["within_1pct"] for u in uavs)),
        "items_late": int(sum(u["items_late"] for u in uavs)),
        "items_missed": int(sum(u["items_missed"] for u in uavs)),
    }


def day_records(scenario: Any, hours: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per day of the horizon (hours 24 d .. 24 d + 23, ``site.date`` + d): measured against predicted,
    from the hour records; ``battery_wh`` is each UAV's battery at the day's last hour end (midnight)."""
    date0 = dt.date.fromisoformat(scenario.site.date)
    days: dict[int, list[dict[str, Any]]] = {}
    for h in hours:
        days.setdefault(h["hour"] // 24, []).append(h)
    return [_day_record(scenario, d, date0 + dt.timedelta(days=d), hs) for d, hs in sorted(days.items())]


def _day_record(scenario: Any, d: int, date: dt.date, hs: list[dict[str, Any]]) -> dict[str, Any]:
    """Day ``d`` (``date``) from its hour records ``hs``."""
    seen = [h for h in hs if h["observed"]]

    def total(key: str) -> float:
        return float(sum(h[key] or 0.0 for h in hs))

    served, harv, used = total("served_users"), total("harvest_wh"), total("consumption_wh")
    keys = ("served_users_planned", "harvest_wh_predicted", "consumption_wh_predicted")
    pred = tuple(total(k) for k in keys)
    last = hs[-1]
    dev = [
        abs(a - b) for a, b in zip(last["battery_wh"], last["battery_wh_predicted"], strict=True)
        if a is not None and b is not None
    ]  # fmt: skip
    return {
        "day": d,
        "date": date.isoformat(),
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
