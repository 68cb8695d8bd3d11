"""The day's summary fed message by message (:class:`DaySummary`): batteries, energy counters,
altitudes and the items reached, kept per UAV as they arrive; hour ends and late items judged on the
way (:mod:`missions.summary.judge`); the document built from it (:mod:`missions.summary.blocks`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uav_twin.missions import gcs
from uav_twin.missions.dialects import plan_missions
from uav_twin.missions.items import HOME, MAV_CMD_NAV_LAND, MissionItem, level_of_alt
from uav_twin.missions.plan import Plan
from uav_twin.missions.summary.blocks import summary_document
from uav_twin.missions.summary.judge import battery_off_plan, is_late, late_event, level_off_plan
from uav_twin.missions.summary.schema import day_epoch_ns
from uav_twin.missions.summary.series import HourSeries
from uav_twin.twin.model import physics

Events = list[tuple[int, str]]


class DaySummary:
    """Measured-vs-predicted day, from telemetry alone.

    ``feed(uav, t_ns, msgname, fields)`` takes every message of :data:`SUMMARY_INPUTS`;
    it returns the deviation events it found (hour ends: battery off by more than 1 % of
    capacity, wrong level; late items).  :meth:`result` gives the summary document.
    """

    def __init__(
        self,
        plan: Plan,
        missions: list[list[MissionItem]] | None = None,
        end_s: float | None = None,
        first_hour: int = 0,
    ):
        self.plan = plan
        self.T, self.N = plan.n_hours, plan.n_uavs
        T, N = self.T, self.N
        self.epoch_ns = day_epoch_ns(plan)
        self.missions = missions if missions is not None else plan_missions(plan)
        self.cap = plan.scenario.battery.capacity_wh
        self.pred_batt = np.asarray(
            plan.predicted.get("battery_wh") or plan.evaluate().battery_end_wh.tolist()
        )
        self.ev = plan.evaluate()
        self.schedule = plan.schedule_array()  # what each hour's level is checked against
        self.batt = [HourSeries(T) for _ in range(N)]
        self.batt_status = [HourSeries(T) for _ in range(N)]
        self.harv = [HourSeries(T) for _ in range(N)]
        self.used = [HourSeries(T) for _ in range(N)]
        self.alt = [HourSeries(T, step=True) for _ in range(N)]
        # the energy loop: the model's and the vehicle's consumption since the window began (Wh), from
        # the energy shadow's records; a vehicle without one (the twin) reports its model's as E_USED
        self.model_used = [HourSeries(T) for _ in range(N)]
        self.vehicle_used = [HourSeries(T) for _ in range(N)]
        self.own_used = [[math.nan, math.nan] for _ in range(N)]  # E_USED at the window's start, end
        self.stands_in = [False] * N  # the energy shadow's battery is the UAV's battery of record
        self.reached: list[dict[int, float]] = [{} for _ in range(N)]
        self.late: list[list[int]] = [[] for _ in range(N)]
        self.inferred = [0] * N  # items known reached from MISSION_CURRENT only (their REACHED was lost)
        self.seq_offset = [0] * N  # re-planned: the vehicle's seq k is item seq_offset + k of self.missions
        self.current = [0] * N  # the furthest current item of each mission (index into self.missions)
        self.replanned_from: int | None = None
        self.end_s = float(T * physics.SECONDS_PER_HOUR if end_s is None else end_s)  # the flown window's end
        self.first_hour = int(first_hour)  # ... and its first hour: hour ends before its start are not judged

    def replace_tail(self, uav: int, hour: int, items: list[MissionItem], tail: list[MissionItem]) -> None:
        """UAV ``uav`` flies ``tail`` (its new mission, hours >= ``hour``) from here on: the summary
        checks the items of the old mission before ``hour`` and then the new ones."""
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
        """Sim s since hour 0 of the Unix time ``t_ns`` (ns)."""
        return (t_ns - self.epoch_ns) / 1e9

    def feed(self, uav: int, t_ns: int, name: str, d: dict[str, Any]) -> Events:
        """Take message ``name`` (its decoded fields ``d``) of UAV ``uav`` at Unix time ``t_ns`` (ns);
        returns the deviation events (log level, text) it completed."""
        if not 0 <= uav < self.N:
            return []
        on = _HANDLERS.get(name)
        if on is None:
            return []
        return on(self, uav, (t_ns - self.epoch_ns) / 1e9, d)

    # ------------------------------------------------------------ one handler per message
    def _on_twin_battery(self, uav: int, t: float, d: dict[str, Any]) -> Events:
        if t <= self.end_s and d.get("model_wh") is not None:
            self.model_used[uav].add(t, d["model_wh"])
            if d.get("vehicle_wh") is not None:
                self.vehicle_used[uav].add(t, d["vehicle_wh"])
        if not d.get("stands_in", True):
            return []  # the vehicle reports its own battery: this shadow only judges its energy
        self.stands_in[uav] = True
        events = self._add_battery(uav, t, d["battery_wh"])
        self.harv[uav].add(t, d["harvest_wh"])
        self.used[uav].add(t, d["used_wh"])
        return events

    def _on_named_value(self, uav: int, t: float, d: dict[str, Any]) -> Events:
        key = d["name"]
        if key == "BATT_WH":
            return self._add_battery(uav, t, d["value"])
        if key == "E_HARV":
            self.harv[uav].add(t, d["value"])
        elif key == "E_USED":
            self.used[uav].add(t, d["value"])
            own = self.own_used[uav]
            if self.first_hour * physics.SECONDS_PER_HOUR <= t <= self.end_s:
                own[0] = d["value"] if math.isnan(own[0]) else own[0]
                own[1] = d["value"]
        return []

    def _on_position(self, uav: int, t: float, d: dict[str, Any]) -> Events:
        events: Events = []
        for b in self.alt[uav].add(t, d["relative_alt"] / 1000.0):
            if b >= self.first_hour:  # the window's start (first_hour:00) on
                events += level_off_plan(self.plan.scenario, uav, b, self.T, self.alt[uav], self.schedule)
        return events

    def _on_battery_status(self, uav: int, t: float, d: dict[str, Any]) -> Events:
        if d["battery_remaining"] >= 0:
            self.batt_status[uav].add(t, d["battery_remaining"] / 100.0 * self.cap)
        return []

    def _on_mission_current(self, uav: int, t: float, d: dict[str, Any]) -> Events:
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
        return []

    def _on_ext_state(self, uav: int, t: float, d: dict[str, Any]) -> Events:
        k = self.current[uav]
        items = self.missions[uav]
        on_ground = d["landed_state"] == gcs.mavlink.MAV_LANDED_STATE_ON_GROUND
        if on_ground and 0 <= k < len(items) and items[k].command == MAV_CMD_NAV_LAND:
            self._infer(uav, k, t)  # on the ground at its landing: the landing is done
        return []

    def _on_reached(self, uav: int, t: float, d: dict[str, Any]) -> Events:
        seq = d["seq"] + self.seq_offset[uav]
        if seq in self.reached[uav]:
            return []
        self.reached[uav][seq] = t
        items = self.missions[uav]
        if 0 <= seq < len(items) and is_late(items[seq], t):
            self.late[uav].append(seq)
            return [late_event(uav, seq, items[seq], t)]
        return []

    def _add_battery(self, uav: int, t: float, wh: float) -> Events:
        """A battery sample (Wh) of the plan's model; the hour ends it completes judged."""
        events: Events = []
        for b in self.batt[uav].add(t, wh):
            if b >= self.first_hour:
                events += battery_off_plan(uav, b, self.T, self.batt[uav], self.pred_batt, self.cap)
        return events

    def _infer(self, uav: int, k: int, t: float) -> None:
        """Item ``k`` of ``uav``'s mission is known done at ``t`` without its MISSION_ITEM_REACHED."""
        if k not in self.reached[uav] and self.missions[uav][k].kind != HOME:
            self.reached[uav][k] = t
            self.inferred[uav] += 1

    # ------------------------------------------------------------ reading it
    def battery_series(self, uav: int) -> HourSeries:
        """``uav``'s battery (Wh): the plan's model's (BATT_WH, the energy shadow), else the vehicle's
        BATTERY_STATUS."""
        return self.batt[uav] if self.batt[uav].t else self.batt_status[uav]

    def energy_wh(self, uav: int) -> tuple[float, float]:
        """(the vehicle's, the model's) consumption over the flown window so far, Wh: the energy
        shadow's records where it has one, else the twin's own E_USED (the model it flies) for both;
        NaN where unknown."""
        m, v = self.model_used[uav], self.vehicle_used[uav]
        if m.t:
            return (v.v[-1] if v.t else math.nan), m.v[-1]
        a, b = self.own_used[uav]
        return b - a, b - a

    def measured_battery_at(self, b: int) -> list[float]:
        """Each UAV's battery at the boundary ``b`` (Wh; NaN: not seen), the state to re-plan from: the
        vehicle's own where it reports one; else its energy shadow's less what the vehicle measured
        beyond the model's consumption, where it measures it."""
        out = []
        for i in range(self.N):
            e = self.batt[i].at_b[b]
            dv = self.vehicle_used[i].at_b[b] - self.model_used[i].at_b[b]
            out.append(e - dv if self.stands_in[i] and math.isfinite(dv) else e)
        return out

    def levels_at(self, b: int, fallback: Any) -> np.ndarray:
        """[N] each UAV's level at the start of hour ``b`` from its logged altitude; ``fallback[i]``
        where the altitude is unknown or between levels."""
        s = self.plan.scenario
        lv = np.array(
            [level_of_alt(s, a) if math.isfinite(a := self.alt[i].at_b[b]) else -1 for i in range(self.N)]
        )
        return np.where(lv >= 0, lv, fallback)

    def result(self) -> dict[str, Any]:
        """The summary document (format :data:`SUMMARY_FORMAT`): plan, totals, days, hours, UAVs."""
        return summary_document(self)


_HANDLERS = {
    "TWIN_BATTERY": DaySummary._on_twin_battery,
    "NAMED_VALUE_FLOAT": DaySummary._on_named_value,
    "GLOBAL_POSITION_INT": DaySummary._on_position,
    "BATTERY_STATUS": DaySummary._on_battery_status,
    "MISSION_CURRENT": DaySummary._on_mission_current,
    "EXTENDED_SYS_STATE": DaySummary._on_ext_state,
    "MISSION_ITEM_REACHED": DaySummary._on_reached,
}
