"""The summary document printed as a table (:func:`format_summary`): per day (several days) or per
hour, per UAV, the deviation forecasts, the link, the totals."""

from __future__ import annotations

import math
from typing import Any


def format_summary(summary: dict[str, Any]) -> str:
    """The printed table: per hour, per UAV, totals."""
    days = summary.get("days") or []
    lines = _day_rows(days) if len(days) > 1 else _hour_rows(summary["hours"])
    lines.append("")
    lines += _uav_rows(summary["uavs"])
    dev = summary.get("deviation")
    if dev:
        lines.append("")
        lines += _deviation_rows(dev)
    lines += _energy_rows(summary.get("energy") or {})
    lines += _link_rows(summary.get("run", {}))
    lines.append("")
    lines.append(_totals_row(summary["totals"]))
    return "\n".join(lines)


def _day_rows(days: list[dict[str, Any]]) -> list[str]:
    """Several days: one row per day (the hours are in summary.json)."""
    lines = ["day  date         objective (pred)      served (pred)   ok   sust  midnight Wh  max|dB| Wh"]
    for d in days:
        bw = [v for v in d["battery_wh"] if v is not None] or [math.nan]
        lines.append(
            f"{d['day']:>3}  {d['date']}  {_f(d['objective'], 1):>9}"
            f" ({_f(d['objective_predicted'], 1):>8})"
            f"  {_f(d['served_users'], 0):>6} ({_f(d['served_users_predicted'], 0):>6})"
            f"  {d['service_ok_hours']:>2}/{d['hours_observed']:<2} {d['sustainable_hours']:>2}"
            f"  {min(bw):>5.0f}-{max(bw):<5.0f}  {_f(d['max_battery_dev_wh'], 2):>8}"
        )
    return lines


def _hour_rows(hours: list[dict[str, Any]]) -> list[str]:
    """One day: one row per hour."""
    lines = ["hour  serving(min)  served/total   rate   ok  harvest Wh (pred)   used Wh (pred)   max|dB| Wh"]
    for h in hours:
        srv = f"{h['n_serving']:>2}/{h['n_serving_planned']:<2}({h['min_serving']:>2})"
        lines.append(
            f"{h['hour']:>4}  {srv:<12}  {_f(h['served_users'], 0):>5}/{_f(h['total_users'], 0):<6}  "
            f"{_f(h['service_rate'], 3):>5}  {'y' if h['service_ok'] else 'N'}"
            f"{'' if h['sustainable'] else '!'}"
            f"  {_f(h['harvest_wh'], 1):>8} ({_f(h['harvest_wh_predicted'], 1):>7})"
            f"  {_f(h['consumption_wh'], 1):>7} ({_f(h['consumption_wh_predicted'], 1):>7})"
            f"  {_f(h['max_battery_dev_wh'], 2):>8}"
        )
    return lines


def _uav_rows(uavs: list[dict[str, Any]]) -> list[str]:
    """One row per UAV."""
    lines = [
        "uav  battery end Wh (pred)   max dev %  harvest Wh (pred)   used Wh (pred)   items reached/late  off"
    ]
    for u in uavs:
        lines.append(
            f"{u['uav']:>3}  {_f(u['battery_end_wh'], 1):>8} ({_f(u['battery_end_wh_predicted'], 1):>7})"
            f"  {_f(u['max_battery_dev_pct'], 2):>8}{'' if u['within_1pct'] else '!'}"
            f"  {_f(u['harvest_wh'], 1):>8} ({_f(u['harvest_wh_predicted'], 1):>7})"
            f"  {_f(u['consumption_wh'], 1):>7} ({_f(u['consumption_wh_predicted'], 1):>7})"
            f"  {u['items_reached']:>3}/{u['items']:<3} {u['items_late']:>3}  {u['hours_off_level']:>3}"
        )
    return lines


def _deviation_rows(dev: dict[str, Any]) -> list[str]:
    """One row per deviation forecast (and one per re-plan it adopted)."""
    lines = []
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
    return lines


def _energy_rows(energy: dict[str, Any]) -> list[str]:
    """One row per UAV whose measured consumption is not its energy model's (none on the twin flying its
    own model)."""
    return [
        f"uav{u['uav']} energy over the window: measured {_f(u['vehicle_wh'], 1)} Wh, the energy model "
        f"{_f(u['model_wh'], 1)} Wh ({_f(u['off_pct'], 1)} %)"
        for u in energy.get("uavs", [])
        if u["vehicle_wh"] is not None and u["model_wh"] is not None and u["vehicle_wh"] != u["model_wh"]
    ]


def _link_rows(run: dict[str, Any]) -> list[str]:
    """The link's row, where the run had protocol retries or silences."""
    if not (run.get("retries", {}).get("total") or run.get("silences")):
        return []
    return [
        f"link: {run['retries']['total']} protocol retries, {len(run.get('silences', []))} silence(s), "
        f"{run.get('missions_lost', 0)} mission(s) lost, "
        f"{run.get('missions_uploaded', 0)} uploaded in flight"
    ]


def _totals_row(t: dict[str, Any]) -> str:
    """The day's totals against the plan and its checks."""
    return (
        f"objective {_f(t['objective'], 2)} (plan {_f(t['objective_predicted'], 2)}); "
        f"served {_f(t['served_users'], 1)}"
        f" (plan {_f(t['served_users_predicted'], 1)}); service ok {t['service_ok_hours']}/{t['hours']} h;"
        f" sustainable {t['sustainable_hours']}/{t['hours']} h; schedule followed: {t['schedule_followed']};"
        f" battery within 1 %: {t['battery_within_1pct']}"
    )


def _f(v: Any, nd: int) -> str:
    return "-" if v is None else f"{v:.{nd}f}"
