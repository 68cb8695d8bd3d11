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

import contextlib
import datetime as dt
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uav_twin.missions import gcs
from uav_twin.missions.items import MissionItem, plan_missions
from uav_twin.missions.mcaplog import McapLog
from uav_twin.missions.monitor import Monitor, VehicleClocks
from uav_twin.missions.plan import Plan
from uav_twin.missions.summary import (
    LOG_ERROR,
    LOG_INFO,
    LOG_WARN,
    day_epoch_ns,
    format_summary,
    summary_path,
)
from uav_twin.missions.twinproc import FleetProcess, start_fleet
from uav_twin.twin.errors import UavTwinError
from uav_twin.twin.io import atomic_write_text


# --------------------------------------------------------------------------- the run
@dataclass
class RunOptions:
    speed: float | None = 720.0  # None: as fast as possible
    base_port: int = 14540
    connect: list[str] | None = None
    answer_timeout_s: float = 15.0  # a vehicle that sends no HEARTBEAT in this long never answered
    silent_s: float = 3.0  # heartbeat silence warning (wall s)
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
            fleet = start_fleet(plan, opts)
        clock = VehicleClocks(epoch_ns, N, getattr(fleet, "clock", None) if fleet is not None else None)
        ex = Monitor(plan, missions, log, clock, opts, warnings)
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
            "missions_uploaded": ex.jobs.uploads,
            "missions_lost": ex.jobs.missions_lost,
            "silences": ex.silences,
        }
        if opts.link_faults is not None or opts.faults or opts.unplugs:
            summary["run"]["faults"] = {
                "link": None if opts.link_faults is None else dict(vars(opts.link_faults)),
                "faulty_uavs": None if opts.faulty_uavs is None else sorted(opts.faulty_uavs),
                "vehicle": [[f.uav, f.at_s, f.kind, f.value] for f in opts.faults],
                "unplugs": [list(u) for u in opts.unplugs],
            }
        if ex.deviations.forecasts or ex.deviations.replans:
            summary["deviation"] = {
                "forecasts": ex.deviations.forecasts,
                "replans": ex.deviations.replans,
                "planned": ex.deviations.planned_outcome,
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


def _stop_vehicles(gs: gcs.GroundStation, ex: Monitor, on_stop: str) -> None:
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
