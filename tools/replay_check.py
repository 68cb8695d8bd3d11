"""The live executor's deviation block re-derived from a replayed log (``summary["deviation_check"]``).

Every forecast record of ``summary["deviation"]`` is re-run with :func:`twin.model.forecast.forecast`
from its own inputs, and the state of each boundary-triggered record is compared with the battery the
log holds at that hour (:func:`check_deviation`).  :func:`comparable` is the part of a summary that a
replay must reproduce exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uav_twin.missions.plan import Plan
from uav_twin.missions.summary import DaySummary
from uav_twin.twin.model.forecast import forecast

# tolerances of the deviation check: the logged records are rounded (state 3, capacity and objective
# 4 decimals), so a re-derived forecast differs by far less than these; the state against the log's
# battery at the hour boundary: the executor's own 0.5 Wh tolerance (see BATT_WH_TOL below)
OBJECTIVE_TOL = 1e-2
BATTERY_END_TOL_WH = 1e-2
BATT_WH_TOL = 0.5
_VIOLATIONS = ("c31_violations", "c32_violations", "empty_battery", "grounded")


@dataclass
class DeviationCheck:
    """The live executor's deviation block re-derived from the log: every forecast record's forecast
    (and re-plan forecast, where the re-plan was adopted) re-run from the record's own inputs, and the
    state of each boundary-triggered record against the battery the log holds at that hour."""

    forecasts: int = 0  # forecast records re-derived
    replan_forecasts: int = 0  # their adopted re-plans' forecasts re-derived
    states: int = 0  # (record, uav) boundary battery values compared with the log
    mismatches: list[str] = field(default_factory=list)  # one line each

    @property
    def ok(self) -> bool:
        return not self.mismatches

    def to_dict(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "forecasts_checked": self.forecasts,
            "replan_forecasts_checked": self.replan_forecasts,
            "states_checked": self.states,
            "mismatches": list(self.mismatches),
        }

    def line(self) -> str:
        head = (
            f"deviation check: {self.forecasts} forecast(s) and {self.replan_forecasts} re-plan forecast(s)"
            f" re-derived, {self.states} boundary battery value(s) against the log"
        )
        if self.ok:
            return head + ": ok"
        return "\n".join(
            [f"{head}: {len(self.mismatches)} MISMATCH(ES)"] + [f"  {m}" for m in self.mismatches]
        )


def comparable(summary: dict[str, Any]) -> dict[str, Any]:
    """The part of a summary that a replay must reproduce.

    Everything but ``run`` (how the run went: retries, silences, timings), ``deviation`` (the live
    executor's forecasts and re-planning decisions: not part of the replayed summary, but re-derived
    from the log by :func:`check_deviation`) and ``deviation_check`` (that check's result).
    """
    return {k: v for k, v in summary.items() if k not in ("run", "deviation", "deviation_check")}


def _compare_forecast(where: str, logged: Any, fc: Any, out: list[str]) -> None:
    """Does the re-derived :class:`twin.model.forecast.Forecast` ``fc`` reproduce ``logged`` (its to_dict)?"""
    if not isinstance(logged, dict):
        out.append(f"{where}: no forecast logged")
        return
    got = fc.to_dict()
    if got["start_hour"] != logged.get("start_hour"):
        out.append(f"{where}: start hour {logged.get('start_hour')} logged, {got['start_hour']} re-derived")
    obj = logged.get("objective")
    if not isinstance(obj, (int, float)) or abs(obj - got["objective"]) > OBJECTIVE_TOL:
        out.append(f"{where}: objective {obj} logged, {got['objective']:.4f} re-derived")
    want = logged.get("battery_end_wh")
    if not isinstance(want, list) or len(want) != len(got["battery_end_wh"]):
        out.append(f"{where}: battery_end_wh {want} logged, {got['battery_end_wh']} re-derived")
    else:
        bad = [
            f"uav{i} {w} vs {g:.3f} Wh"
            for i, (w, g) in enumerate(zip(want, got["battery_end_wh"], strict=True))
            if not isinstance(w, (int, float)) or abs(w - g) > BATTERY_END_TOL_WH
        ]
        if bad:
            out.append(f"{where}: battery at the day's end logged vs re-derived: {', '.join(bad)}")
    for key in _VIOLATIONS:
        if logged.get(key, []) != got[key]:
            out.append(f"{where}: {key} {logged.get(key)} logged, {got[key]} re-derived")


@dataclass(frozen=True)
class _State:
    """A forecast record's measured state: at the start of hour ``b``, battery ``e`` (Wh, [N]),
    capacity ``cap`` (Wh, [N]), ``failed`` ([N])."""

    b: int
    e: np.ndarray
    cap: np.ndarray
    failed: np.ndarray


def _record_state(plan: Plan, rec: dict[str, Any], where: str, out: list[str]) -> _State | None:
    """The state of forecast record ``rec``, or None (a mismatch in ``out``) when it is unreadable or
    does not fit the plan."""
    T, N = plan.n_hours, plan.n_uavs
    try:
        b = int(rec["state_at_hour"])
        e = np.asarray(rec["state_wh"], dtype=float)
        cap = np.asarray(rec["capacity_wh"], dtype=float)
        failed = np.asarray(rec["failed"], dtype=bool)
    except (KeyError, TypeError, ValueError) as err:
        out.append(f"{where}: unreadable record ({err!r})")
        return None
    if not 1 <= b < T or not (e.shape == cap.shape == failed.shape == (N,)):
        out.append(f"{where}: state at hour {b} for {e.shape} UAVs does not fit the plan ({T} h, {N} UAVs)")
        return None
    return _State(b, e, cap, failed)


@dataclass
class _Rederive:
    """The walk over a deviation block's forecast records, in order: ``sched`` is the schedule in
    force ([T, N], each adopted re-plan applied), ``adopted`` the re-plans adopted so far."""

    plan: Plan
    day: DaySummary
    replans: list[dict[str, Any]]
    sched: np.ndarray
    chk: DeviationCheck = field(default_factory=DeviationCheck)
    adopted: int = 0

    def forecast(self, st: _State, sched: np.ndarray, lv: np.ndarray) -> Any:
        """The forecast from ``st`` with levels ``lv`` under ``sched`` (the whole day's schedule)."""
        plan = self.plan
        served, total = np.asarray(plan.served_users), np.asarray(plan.total_users)
        return forecast(plan.scenario, sched[st.b :], served, total, st.b, st.e, lv, st.cap, st.failed)

    def record(self, k: int, rec: dict[str, Any]) -> None:
        """Forecast record ``k``: its forecast re-run, and the re-plan it adopted."""
        where = f"forecast {k} (at {rec.get('at_h')} h)"
        st = _record_state(self.plan, rec, where, self.chk.mismatches)
        if st is None:
            return
        lv = self.levels(rec, st, where)
        self.chk.forecasts += 1
        _compare_forecast(where, rec.get("forecast"), self.forecast(st, self.sched, lv), self.chk.mismatches)
        if not rec.get("replanned"):
            return
        if self.adopted >= len(self.replans):
            self.chk.mismatches.append(f"{where}: re-planned, but no re-plan {self.adopted} in the block")
            return
        self.adopted += 1
        self.replan(rec, st, lv, where)

    def levels(self, rec: dict[str, Any], st: _State, where: str) -> np.ndarray:
        """The levels the executor forecast record ``rec`` from; for an hour-boundary check
        (``underway``) the log's levels at that hour, its state checked against the log's battery."""
        b, sched, chk = st.b, self.sched, self.chk
        if not rec.get("underway"):
            return sched[b - 1].copy()
        lv = self.day.levels_at(b, sched[b - 1])  # an hour-boundary check: levels and state measured at b
        measured = self.day.measured_battery_at(b) if rec.get("state_measured") else None
        for i in range(len(st.e)):
            meas = self.day.batt[i].at_b[b] if measured is None else measured[i]
            if not math.isfinite(meas):
                continue  # no BATT_WH at that hour in the log: the executor used its prediction
            chk.states += 1
            if abs(meas - st.e[i]) > BATT_WH_TOL:
                chk.mismatches.append(
                    f"{where}: uav{i} state {st.e[i]:.3f} Wh logged, the log's battery at {b:02d}:00 is "
                    f"{meas:.3f} Wh"
                )
        return lv

    def replan(self, rec: dict[str, Any], st: _State, lv: np.ndarray, where: str) -> None:
        """The re-plan record ``rec`` adopted (the last counted): its forecast re-run from the record's
        state and levels under its schedule, which is in force from here on."""
        n = self.adopted - 1
        rp, out = self.replans[n], self.chk.mismatches
        try:
            r = int(rp["from_hour"])
            new = self.sched.copy()
            new[r:] = np.asarray(rp["schedule"], dtype=np.int64)
        except (KeyError, TypeError, ValueError) as err:
            out.append(f"{where}: unreadable re-plan {n} ({err!r})")
            return
        fc_new = self.forecast(st, new, lv)
        self.chk.replan_forecasts += 1
        _compare_forecast(f"{where}, re-plan from hour {r}", rec.get("replan_forecast"), fc_new, out)
        _compare_forecast(f"re-plan {n} (from hour {r})", rp.get("forecast"), fc_new, out)
        self.sched = new


def check_deviation(plan: Plan, day: DaySummary, deviation: dict[str, Any]) -> DeviationCheck:
    """Re-derive the live executor's ``deviation`` block (``summary["deviation"]``) from the log.

    Each forecast record is re-run with :func:`twin.model.forecast.forecast` from its own inputs: the
    plan's scenario and P2 tables; the schedule then in force (the plan's, with the schedule of each
    re-plan adopted by an earlier record from its ``from_hour`` on); ``state_at_hour``, ``state_wh``,
    ``capacity_wh``, ``failed``; and the levels the executor used, which it does not record: for a
    boundary check (``underway``) the level of each UAV's altitude at that hour in the log
    (:meth:`DaySummary.levels_at`), for a fault the schedule's level of the hour before.  An
    adopted re-plan's ``replan_forecast`` is re-run the same way under its new schedule.  The state of
    a boundary-triggered record must be the BATT_WH the log holds at that hour (within
    ``BATT_WH_TOL``), where the log holds one; for a record with ``state_measured`` (a re-planning run),
    that battery less what the vehicle measured beyond the model (:meth:`DaySummary.measured_battery_at`).
    """
    replans = list(deviation.get("replans") or [])
    walk = _Rederive(plan, day, replans, plan.schedule_array().astype(np.int64))
    for k, rec in enumerate(deviation.get("forecasts") or []):
        walk.record(k, rec)
    if walk.adopted != len(replans):
        walk.chk.mismatches.append(
            f"{len(replans)} re-plan(s) in the block, {walk.adopted} adopted by its forecast records"
        )
    return walk.chk
