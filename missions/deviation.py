"""Deviations from the plan during the day: the measured state (or a vehicle's battery fault) against
the prediction, the rest of the day forecast from it (:func:`twin.model.forecast.forecast`), and with a
re-planner the rest of the day re-planned and the changed UAVs sent new missions."""

from __future__ import annotations

import dataclasses
import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from uav_twin.missions import gcs
from uav_twin.missions.items import MOVE, WAIT, MissionItem, home_xy, uav_legs
from uav_twin.missions.plan import Plan
from uav_twin.missions.summary import BATTERY_TOL_FRAC, LOG_INFO, LOG_WARN, DaySummary, rounded
from uav_twin.twin.model import physics

if TYPE_CHECKING:
    from uav_twin.missions.clocks import VehicleClocks
    from uav_twin.missions.events import RunEvents
    from uav_twin.missions.silence import SilenceWatch
    from uav_twin.missions.tracking import VehicleState
    from uav_twin.missions.uploads import UploadJobs
    from uav_twin.twin.model.forecast import Forecast, Replanner


def waypoints_for(plan: Plan, schedule: np.ndarray) -> tuple:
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


CAP_TOL_WH = 0.5  # a capacity this much below the one known is a capacity fault
ENERGY_FLOOR_FRAC = 0.03  # the energy watch judges once the model has used this share of the capacity


def _move(it: MissionItem) -> tuple:
    """What a move item does (not when): command, target, level."""
    return (it.command, it.x, it.y, it.z, it.hour)


class DeviationWatch:
    """What the run knows of each battery and of the schedule it flies, checked at every hour against
    the day's ``summary``; with a ``replanner``, the rest of the day re-planned when it breaks and the
    changed missions uploaded (``jobs``)."""

    def __init__(
        self,
        plan: Plan,
        summary: DaySummary,
        clock: VehicleClocks,
        events: RunEvents,
        states: list[VehicleState],
        silence: SilenceWatch,
        jobs: UploadJobs,
        replanner: Replanner | None = None,
        energy_tol_frac: float = 0.10,
    ):
        self.plan, self.summary, self.clock, self.events = plan, summary, clock, events
        self.energy_tol_frac = energy_tol_frac
        self.energy_warned: dict[int, dict[str, Any]] = {}  # uav -> what parted (the first time)
        self.states, self.silence, self.jobs, self.replanner = states, silence, jobs, replanner
        s = plan.scenario
        N = len(states)
        self.cap = [float(s.battery.capacity_wh)] * N  # what each battery holds now (faults)
        self.failed = [False] * N
        self.lost: set[int] = set()  # failed by its link (left on the ground), not by its battery
        self._fault_news = False
        self._fault_events: list[tuple[int, float, float]] = []  # (uav, sim s, BATT_WH before)
        self.schedule = plan.schedule_array()  # the schedule being flown (re-planned: changed)
        self.pred = np.asarray(summary.pred_batt, dtype=float).copy()  # [T, N] its battery
        # the next hour boundary to check the measured state at: the flown window's start on
        self._next_b = max(1, summary.first_hour)
        self._reported: str | None = None
        self.forecasts: list[dict[str, Any]] = []
        self.replans: list[dict[str, Any]] = []
        self.planned_outcome: dict[str, Any] | None = None

    def _t_s(self, t_ns: int) -> float:
        return (t_ns - self.clock.epoch_ns) / 1e9

    def named_value(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        if d["name"] == "BATT_CAP":
            self.capacity(i, d["value"], self._t_s(t_ns))

    def battery_status(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        self.battery_state(i, d["charge_state"], self._t_s(t_ns))

    def energy(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        """The energy shadow's record (``TWIN_BATTERY``) of vehicle ``i``: the first time its measured
        consumption since the window began parts from the model's by more than ``energy_tol_frac`` of
        the model's (once the model has used :data:`ENERGY_FLOOR_FRAC` of the capacity), a warning."""
        v, m = d.get("vehicle_wh"), d.get("model_wh")
        if i in self.energy_warned or v is None or m is None:
            return
        if m < ENERGY_FLOOR_FRAC * self.plan.scenario.battery.capacity_wh:
            return
        off = (v - m) / m
        if abs(off) <= self.energy_tol_frac:
            return
        at_h = self._t_s(t_ns) / 3600.0
        self.energy_warned[i] = {"uav": i, "at_h": round(at_h, 4), "vehicle_wh": v, "model_wh": m}
        self.events.event(
            LOG_WARN,
            f"uav{i}: the vehicle measured {v:.1f} Wh since the window began, the energy model {m:.1f} Wh "
            f"({off * 100:+.0f} %, more than {self.energy_tol_frac * 100:g} %) at {at_h:.2f} h: the airframe "
            "flying is not the model's (fit one from this log: uav-twin calibrate LOG --out fitted.toml)",
            t_ns,
            kind="energy",
        )

    def capacity(self, i: int, wh: float, t_s: float) -> None:
        """Vehicle ``i`` reports its battery holds at most ``wh`` now (NAMED_VALUE_FLOAT BATT_CAP)."""
        if wh < self.cap[i] - CAP_TOL_WH and not self.failed[i]:
            self.cap[i] = wh
            self._fault_news = True
            self._fault_events.append((i, t_s - 1e-3, self.states[i].battery_wh))  # before this BATT_WH

    def vehicle_lost(self, i: int, t_s: float) -> None:
        """Vehicle ``i`` was left on the ground at simulated ``t_s`` (its link or itself failed): the
        rest of the day is forecast, and with a replanner re-planned, with it grounded."""
        if not self.failed[i]:
            self.failed[i] = True
            self.lost.add(i)
            self._fault_news = True
            self._fault_events.append((i, t_s, math.nan))

    def battery_state(self, i: int, charge_state: int, t_s: float) -> None:
        """Vehicle ``i``'s BATTERY_STATUS.charge_state: FAILED means its battery is gone."""
        if charge_state == gcs.mavlink.MAV_BATTERY_CHARGE_STATE_FAILED and not self.failed[i]:
            self.failed[i] = True
            self._fault_news = True
            self._fault_events.append((i, t_s - 1e-3, self.states[i].battery_wh))

    def check_hours(self, sim: float) -> None:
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
                "left on the ground"
                if i in self.lost
                else "battery failed"
                if self.failed[i]
                else f"capacity now {self.cap[i]:.0f} Wh, {drop:+.1f} Wh"
            )
            self.deviation(h + 1, e, self.schedule[h], f"uav{i} {what} at {t_f / 3600:.2f} h", False)
        while self._next_b < T:
            b = self._next_b
            # re-planning: from the state the vehicles measured where they measure their consumption
            vals = (
                self.summary.measured_battery_at(b)
                if self.replanner is not None
                else [ser.at_b[b] for ser in self.summary.batt]
            )
            if (
                not all(math.isfinite(v) or self.silence.silent[k] for k, v in enumerate(vals))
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
                self.deviation(
                    b, e, lv, f"battery at {b:02d}:00 off the plan: {why or 'fault reported'}", True
                )

    def deviation(self, b: int, e: np.ndarray, lv: np.ndarray, why: str, underway: bool) -> None:
        """The state at the start of hour ``b`` (measured, or expected from a fault's measured drop)
        does not fit the plan: forecast the rest of the day; with a replanner, re-plan it.

        ``underway``: hour b has begun (a boundary check), so it is flown as planned and the re-plan
        starts at b + 1; else (a fault mid hour b - 1) the re-plan starts at b."""
        from uav_twin.twin.model.forecast import forecast

        plan, s = self.plan, self.plan.scenario
        T = self.summary.T
        t_ns = self.clock.now_ns()
        served, total = np.asarray(plan.served_users), np.asarray(plan.total_users)
        cap = np.asarray(self.cap)
        lv = np.asarray(lv, dtype=np.int64)
        fc = forecast(s, self.schedule[b:], served, total, b, e, lv, cap, self.failed)
        rec: dict[str, Any] = {
            "at_h": round(self._t_s(t_ns) / 3600.0, 4),
            "state_at_hour": b,
            "trigger": why,
            "underway": underway,
            "state_wh": [rounded(v, 3) for v in e],
            # re-planning: the state as the vehicles measured it (DaySummary.measured_battery_at)
            "state_measured": self.replanner is not None,
            "capacity_wh": list(map(rounded, cap)),
            "failed": list(self.failed),
            "forecast": fc.to_dict(),
            "breaks": fc.describe(s) if fc.breaks else None,
        }
        self.forecasts.append(rec)
        if self.planned_outcome is None:
            self.planned_outcome = {
                "objective": rounded(self.summary.ev.objective),
                "served_users": rounded(self.summary.ev.served_users.sum()),
            }
        msg = f"deviation ({why}); the rest of the day from {b:02d}:00 as planned: {fc.describe(s)}"
        if msg != self._reported:
            self._reported = msg
            self.events.event(LOG_WARN if fc.breaks else LOG_INFO, msg, t_ns, kind="forecast")
        if not underway:
            self.pred[b - 1] = e  # the end of the current hour as now expected
        self.pred[b:] = fc.battery_end_wh  # later deviations: from this forecast (re-planned: replaced)
        r = b + 1 if underway else b  # first hour that may change
        if not fc.breaks or self.replanner is None or r >= T:
            rec["replanned"] = False
            return
        self._replan(rec, fc, b, r, e, lv, underway, t_ns)

    def _replan(
        self,
        rec: dict[str, Any],
        fc: Forecast,
        b: int,
        r: int,
        e: np.ndarray,
        lv: np.ndarray,
        underway: bool,
        t_ns: int,
    ) -> None:
        """Re-plan hours ``r`` .. from the state at ``b`` (``fc``: its forecast as planned) and fly the
        new schedule if its forecast is better; ``rec`` (the forecast's record) is told what came of it."""
        from uav_twin.twin.model.forecast import better, forecast

        s = self.plan.scenario
        served, total = np.asarray(self.plan.served_users), np.asarray(self.plan.total_users)
        cap = np.asarray(self.cap)
        e_r, lv_r = (fc.battery_end_wh[0], fc.schedule[0]) if underway else (e, lv)
        t0 = time.perf_counter()
        try:
            tail = np.asarray(
                self.replanner(s, served, total, r, e_r, lv_r, cap, self.failed), dtype=np.int64
            )
            rec["replan_s"] = round(time.perf_counter() - t0, 4)  # wall s the re-planner took
        except Exception as err:  # a planner failure must not end the day: report it
            self.events.event(LOG_WARN, f"re-planning from hour {r} failed: {err}", t_ns, kind="replan")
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
            self.events.event(
                LOG_WARN, f"re-plan from hour {r}: no better schedule found; flying on", t_ns, kind="replan"
            )
            return
        rec["replanned"] = True
        rec["replan_breaks"] = fc_new.describe(s) if fc_new.breaks else None
        self.adopt(r, b, new, fc_new, t_ns)

    def _tail(self, plan: Plan, i: int, b0: int, r: int, now_s: float) -> list[MissionItem]:
        """UAV ``i``'s new mission: its steps of hours >= ``b0`` in its dialect, from now (a wait whose
        hour has begun is left out: the moves of the hour under way are flown again from where it is,
        and are not late)."""
        legs = [g for g in uav_legs(plan, i) if g.hour >= b0 and not (g.kind == WAIT and g.expect_s <= now_s)]
        shift = self.clock.shift_ns[i] / 1e9
        d = self.states[i].dialect
        items = d.render(legs, plan.origin, home_xy(plan.scenario, i), now_s, shift)
        return [dataclasses.replace(it, expect_s=math.inf) if 0 <= it.hour < r else it for it in items]

    def adopt(self, r: int, b: int, new: np.ndarray, fc_new: Forecast, t_ns: int) -> None:
        """Fly ``new`` from hour r on (``fc_new``: its forecast from hour b): new missions to the UAVs
        whose moves changed.  A new mission holds the steps of hours >= r - 1 (those of the hour under
        way are flown again from where the UAV is), so its start never cuts a move short."""
        b0 = max(r - 1, 0)
        plan = self.plan
        newplan = dataclasses.replace(
            plan,
            schedule=tuple(tuple(int(v) for v in row) for row in new),
            waypoints=waypoints_for(plan, new),
        )
        now_s = self._t_s(t_ns)
        changed = []
        for i in range(len(self.states)):
            if self.failed[i]:
                continue  # its battery failed: the twin lands it; nothing to fly
            items = self._tail(newplan, i, b0, r, now_s)
            moves = [_move(it) for it in items if it.kind == MOVE]
            if moves == [_move(it) for it in self.summary.missions[i] if it.hour >= b0 and it.kind == MOVE]:
                continue
            changed.append(i)

            def done(i: int = i, tail: list[MissionItem] = items) -> None:
                self.summary.replace_tail(i, b0, self.summary.missions[i], tail)

            self.jobs.add(i, self.jobs.upload(i, items, 0, on_done=done))
        pred = self.pred.copy()
        pred[b:] = fc_new.battery_end_wh
        self.schedule = new
        self.pred = pred
        self.summary.replace_schedule(new, pred)
        self.summary.replanned_from = r
        self.replans.append(
            {
                "at_h": round(self._t_s(t_ns) / 3600.0, 4),
                "from_hour": r,
                "uavs_uploaded": changed,
                "schedule": new[r:].tolist(),
                "forecast": fc_new.to_dict(),
            }
        )
        self.events.event(
            LOG_WARN,
            f"re-planned hours {r}-{self.summary.T - 1} from the measured state: new missions for "
            f"{', '.join(f'uav{i}' for i in changed) or 'no UAV'}; forecast objective {fc_new.objective:.1f}"
            f" (served {fc_new.served_users.sum():.1f}): {fc_new.describe(plan.scenario)}",
            t_ns,
            kind="replan",
        )
