"""What a run records of itself: the log's metadata (the plan and scenario first, then the run: what
replay needs to summarise the same day) and the summary's ``run`` block (the run's figures, its links,
faults, failures, stop)."""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import math
import time
from typing import TYPE_CHECKING, Any

from uav_twin.missions import gcs
from uav_twin.missions.items import MissionItem
from uav_twin.missions.mcaplog import McapLog
from uav_twin.missions.plan import Plan
from uav_twin.twin.model import physics

if TYPE_CHECKING:
    from uav_twin.missions.config import RunConfig
    from uav_twin.missions.launch import Params
    from uav_twin.missions.watch import DayWatch, Watch
    from uav_twin.missions.window import Window


def write_header(log: McapLog, plan: Plan, epoch_ns: int) -> None:
    """The plan and its scenario, as metadata and attachments, first in the log."""
    plan_json = json.dumps(plan.to_dict())
    scen_json = json.dumps(plan.scenario.to_dict())
    log.metadata("plan", {"json": plan_json, "n_uavs": str(plan.n_uavs), "n_hours": str(plan.n_hours)})
    log.metadata("scenario", {"json": scen_json})
    log.attach("plan.json", "application/json", plan_json.encode(), epoch_ns)
    log.attach("scenario.json", "application/json", scen_json.encode(), epoch_ns)
    log.flush()


def write_run(
    log: McapLog, w: Watch, missions: list[list[MissionItem]], cfg: RunConfig, window: Window
) -> None:
    """The run's metadata, once the missions are made: what replay needs to summarise the same day
    (which also begins here: what was logged before is in an earlier chunk)."""
    log.flush()
    win = {"first_hour": window.first_hour, "start_s": window.start_s, "end_s": window.end_s}
    log.metadata(
        "run",
        {
            "speed": "max" if cfg.speed is None else str(cfg.speed),
            "connect": " ".join(cfg.connect or []),
            "sitl": cfg.sitl.autopilot or "",
            "started_utc": dt.datetime.now(dt.UTC).isoformat(),
            "autopilots": json.dumps([st.dialect.name for st in w.states]),
            "window": json.dumps(win),
            "shadow": json.dumps([st.shadow is not None for st in w.states]),
            "missions": json.dumps([[it.to_dict() for it in m] for m in missions]),
        },
    )
    w.views.plan_battery(window.first_hour, math.ceil(window.end_s / 3600.0))
    log.flush()


def link_record(lk: gcs.Link) -> dict[str, Any]:
    """What the ground station measured on a link: its protocol steps, the vehicle's frames lost."""
    steps = lk.steps_answered + lk.steps_lost
    return {
        "rtt_ms": None if lk.srtt is None else round(lk.srtt * 1000.0, 2),
        "step_timeout_s": round(lk.step_timeout(), 3),
        "step_loss": round(lk.steps_lost / steps, 4) if steps else None,
        "steps": steps,
        "frame_loss": round(lk.frames.loss(), 4),
        "frames": lk.frames.seen,
    }


def vehicle_failures(failed: dict[int, str], summary: dict[str, Any], plan: Plan) -> list[dict[str, Any]]:
    """Per failed vehicle: why, and the hours it was planned to serve in whose service floor failed."""
    sched = plan.schedule_array()
    hours = summary["hours"]
    return [
        {
            "uav": i,
            "reason": why,
            "hours_lost": [
                h["hour"] for h in hours if sched[h["hour"], i] == physics.SERVE and not h["service_ok"]
            ],
        }
        for i, why in sorted(failed.items())
    ]


def summary_document(
    w: Watch,
    day: DayWatch,
    gs: gcs.GroundStation,
    plan: Plan,
    cfg: RunConfig,
    window: Window,
    log_name: str,
    wall0: float,
    stopped: str | None,
    params: Params,
) -> dict[str, Any]:
    """The summary document: the day's (:meth:`DaySummary.result`) and the run's block."""
    summary = day.summary.result()
    summary["log"] = log_name
    summary["run"] = run_block(w, day, gs, cfg, window, wall0, params)
    summary["run"]["vehicle_failures"] = vehicle_failures(w.failed, summary, plan)
    summary["run"]["missions_uploaded"] = w.jobs.uploads
    summary["run"]["missions_lost"] = w.jobs.missions_lost
    summary["run"]["silences"] = w.silence.silences
    faults = cfg.faults
    if faults.link is not None or faults.vehicle or faults.unplugs:
        summary["run"]["faults"] = {
            "link": None if faults.link is None else dict(vars(faults.link)),
            "faulty_uavs": None if faults.faulty_uavs is None else sorted(faults.faulty_uavs),
            "vehicle": [[f.uav, f.at_s, f.kind, f.value] for f in faults.vehicle],
            "unplugs": [list(u) for u in faults.unplugs],
        }
    dev = day.deviation
    if dev.forecasts or dev.replans:
        summary["deviation"] = {
            "forecasts": dev.forecasts,
            "replans": dev.replans,
            "planned": dev.planned_outcome,
        }
    if stopped:
        summary["run"]["stopped"] = {
            "signal": stopped,
            "at_h": round((w.clock.now_ns() - w.clock.epoch_ns) / 3.6e12, 4),
            "on_stop": cfg.on_stop,
        }
    with contextlib.suppress(Exception):  # a twin that stopped answering is not counted
        summary["run"].update(w.vehicles.record(w.router.received))
    return summary


def run_block(
    w: Watch,
    day: DayWatch,
    gs: gcs.GroundStation,
    cfg: RunConfig,
    window: Window,
    wall0: float,
    params: Params,
) -> dict[str, Any]:
    """The run's figures: its speed, wall time, messages, vehicles, window, links, retries."""
    links = gs.links
    return {
        "speed": "max" if cfg.speed is None else cfg.speed,
        "wall_s": round(time.monotonic() - wall0, 3),
        "messages_logged": w.router.log.messages,
        "mavlink_messages": w.router.received,
        "warnings": len(w.events.warnings),
        "connect": list(cfg.connect or []),
        "sitl": cfg.sitl.autopilot,
        "autopilots": [st.dialect.name for st in w.states],
        "window": {
            "first_hour": window.first_hour,
            "start_s": round(window.start_s, 3),
            "end_s": window.end_s,
        },
        "params": [[[n, a, round(r, 6)] for n, a, r in ps] for ps in params],
        "bad_frames": sum(lk.bad[0] for lk in links),
        "attached": bool(cfg.attach),
        "signed": cfg.link.signing_key is not None,
        "restarts": {"total": sum(lk.restarts for lk in links), "per_uav": [lk.restarts for lk in links]},
        "links": [link_record(lk) for lk in links],
        "retries": {
            "total": sum(lk.retries for lk in links),
            "per_uav": [lk.retries for lk in links],
            "items_inferred": sum(day.summary.inferred),
        },
    }
