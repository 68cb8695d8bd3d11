"""Fly a plan's day: bring the vehicles up, missions up, start, watch every vehicle, log everything.

:func:`run_plan` is ``uav-twin run``.  It listens on one UDP endpoint per UAV and starts the
vehicles: the embedded twin (:class:`twin.emulator.fleet.FleetEmulator`, paused at 00:00), one SITL autopilot
per UAV (:mod:`missions.sitl`), or none when ``connect`` names vehicles that already run.  It brings
them up each in its own autopilot's dialect (:mod:`missions.bringup`, :mod:`missions.dialects`: which
autopilot, ready to fly, telemetry, parameters), makes each UAV's mission for its autopilot, uploads
them all concurrently (read back and compared by meaning), starts them, and then, until the end of the
flown window, logs every MAVLink message to the MCAP log (:mod:`missions.mcaplog`) and watches the day
against the plan's prediction (:mod:`missions.monitor`).  The summary (:mod:`missions.summary`) is fed
the exact dicts that go into the log, so ``uav-twin replay`` reproduces it.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uav_twin.missions import gcs
from uav_twin.missions.bringup import (
    first_item,
    identify,
    own_battery,
    param_job,
    run_jobs,
    start_job,
    stream_job,
    wait_ready,
)
from uav_twin.missions.clocks import VehicleClocks
from uav_twin.missions.config import RunConfig, StopRequest
from uav_twin.missions.dialects import flown_by_twin, uav_mission
from uav_twin.missions.items import MissionItem
from uav_twin.missions.mcaplog import McapLog
from uav_twin.missions.monitor import Monitor
from uav_twin.missions.plan import Plan
from uav_twin.missions.shadow import EnergyShadow
from uav_twin.missions.summary import (
    LOG_ERROR,
    LOG_INFO,
    LOG_WARN,
    format_summary,
    summary_path,
)
from uav_twin.missions.twinproc import start_fleet
from uav_twin.missions.vehicles import ConnectedVehicles, Vehicles
from uav_twin.missions.window import Window, flown_window
from uav_twin.twin.model import physics
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.io import atomic_write_text

if TYPE_CHECKING:
    from uav_twin.missions.sitl import SitlFleet
    from uav_twin.twin.model.forecast import Replanner


@dataclass
class RunResult:
    summary: dict[str, Any]
    log_path: Path
    summary_path: Path
    messages: int
    wall_s: float
    warnings: list[str] = field(default_factory=list)
    mcap_bytes: int = 0


def _endpoints(plan: Plan, cfg: RunConfig, sitl: SitlFleet | None) -> list[tuple[str, int]]:
    if cfg.connect:
        return [gcs.parse_url(u) for u in cfg.connect]
    if sitl is not None:
        return sitl.endpoints
    return [("127.0.0.1", cfg.base_port + i) for i in range(plan.n_uavs)]


def _start_sitl(plan: Plan, cfg: RunConfig, start_s: float) -> SitlFleet | None:
    """One SITL vehicle per UAV at its home, its clock at the window's start, or None."""
    if not cfg.sitl.autopilot:
        return None
    from uav_twin.missions.sitl import sitl_fleet

    sc = cfg.sitl
    return sitl_fleet(plan, sc.autopilot, sc.dir, sc.speed, start_s, cfg.base_port).__enter__()


def _open_links(plan: Plan, cfg: RunConfig, sitl: SitlFleet | None) -> gcs.GroundStation:
    gs = gcs.GroundStation.listen(_endpoints(plan, cfg, sitl))  # port in use -> LinkError
    if sitl is not None:
        for lk, v in zip(gs.links, sitl.vehicles, strict=True):
            lk.remote = v.remote  # PX4 answers whoever writes to its link first
    if cfg.link.signing_key is not None:
        from uav_twin.twin.emulator.signing import enable_signing

        for lk in gs.links:
            enable_signing(lk.mav, cfg.link.signing_key, link_id=lk.index)
    return gs


def _wait_heartbeats(gs: gcs.GroundStation, ex: Monitor, cfg: RunConfig, vehicles: Vehicles) -> None:
    """Every vehicle's first HEARTBEAT; one that never answers is left on the ground while the others
    fly (all silent, or attaching: one line, a link failure)."""
    timeout_s = cfg.link.answer_timeout_s
    silent = gs.wait_heartbeats(timeout_s)
    if vehicles.dead():
        raise UavTwinError(vehicles.dead()[0])  # the build would not run: bad input
    if silent and len(silent) < len(gs.links) and not cfg.attach:
        for lk in silent:
            _leave_on_ground(ex, lk.index, f"never answered: no HEARTBEAT in {timeout_s:g} s")
            ex.silent[lk.index] = True  # the day's clock follows the others
        return
    if silent:
        lk = silent[0]
        more = f" (and {len(silent) - 1} more)" if len(silent) > 1 else ""
        raise gcs.LinkError(
            f"vehicle {lk.index} (udp {lk.host}:{lk.port}) never answered: no HEARTBEAT in "
            f"{timeout_s:g} s{more}"
        )


def _streams(lk: gcs.Link, d: Any, shadow: bool):
    yield from stream_job(lk, d, ready=True)
    if shadow:
        yield from stream_job(lk, d)
    return None


def _bring_up(gs: gcs.GroundStation, ex: Monitor, plan: Plan, cfg: RunConfig, vehicles: Vehicles) -> None:
    """Autopilots, readiness, the fleet check, telemetry and parameters, every vehicle at once."""
    _wait_heartbeats(gs, ex, cfg, vehicles)
    ex.dialects = identify(gs, skip=set(ex.failed))
    if not cfg.connect and not cfg.sitl.autopilot:  # the embedded twin: expect the timing it flies
        ex.dialects = [flown_by_twin(d, cfg.twin.timing) for d in ex.dialects]
    # a vehicle that reports no battery energy of its own gets the energy shadow and its telemetry,
    # asked for (and the rest turned down) at once; every vehicle what tells when it may fly
    own = own_battery(gs, ex)
    live = [i for i in range(plan.n_uavs) if i not in ex.failed]
    jobs = {i: _streams(gs.links[i], ex.dialects[i], not own[i]) for i in live}
    run_jobs(gs, jobs, deadline_s=30.0)
    _fail_vehicles(gs, ex, wait_ready(gs, ex, cfg.sitl.ready_timeout_s))
    ex.check_fleet(gs)
    shadow = [not b for b in own]
    ex.params = [[] for _ in range(plan.n_uavs)]
    live = [i for i in live if i not in ex.failed]
    jobs = {i: param_job(gs.links[i], ex.dialects[i], plan.scenario, ex.params[i]) for i in live}
    _fail_vehicles(gs, ex, {i: err for i, err in run_jobs(gs, jobs, deadline_s=300.0).items() if err})
    ex.event(LOG_INFO, "vehicles ready: " + ", ".join(f"uav{i} {d.name}" for i, d in enumerate(ex.dialects)))
    ex.wants_shadow = shadow


def _make_missions(ex: Monitor, plan: Plan, window: Window) -> list[list[MissionItem]]:
    """Each vehicle's mission for its dialect, on its clock, for the flown ``window``."""
    clock = ex.clock
    late = [i for i in range(plan.n_uavs) if window.late(clock.plan_s(i))]
    if late:
        ex.event(
            LOG_WARN, f"uav{late[0]}: the bring-up took longer than allowed: its first moves may be late"
        )
    w = window
    return [
        uav_mission(plan, i, d, w.first_hour, w.last_hour, w.start_s, clock.shift_ns[i] / 1e9)
        for i, d in enumerate(ex.dialects)
    ]


def _begin_shadows(ex: Monitor, plan: Plan, day: Window) -> None:
    s = plan.scenario
    pred = ex.summary.pred_batt
    for i, want in enumerate(ex.wants_shadow):
        if want:
            e0 = float(pred[day.first_hour - 1][i]) if day.first_hour else plan.start_batteries()[i]
            ex.shadows[i] = EnergyShadow(s, e0, day.first_hour * 3600.0)


def _upload(gs, ex: Monitor, missions: list[list[MissionItem]], cfg: RunConfig) -> list[bool]:
    N = len(missions)
    why = _held_missions(gs, ex, missions) if cfg.attach else ["not attached"] * N
    held = [w is None for w in why]
    todo = [i for i in range(N) if not held[i] and i not in ex.failed]
    if todo:
        sub = gcs.GroundStation([gs.links[i] for i in todo])
        sub.on_message = gs.on_message
        cmp = [ex.dialects[i].first_difference for i in todo]
        errors = gcs.upload_and_verify(
            sub, [missions[i] for i in todo], cfg.link.upload_attempts, cmp, cfg.link.upload_deadline_s
        )
        lost = {i: f"mission not uploaded ({e})" for i, e in zip(todo, errors, strict=True) if e}
        _fail_vehicles(gs, ex, lost)
    if cfg.attach:
        ex.event(LOG_INFO, f"attached: {sum(held)} UAV(s) hold their mission, {len(todo)} re-uploaded")
        for i in todo:
            ex.event(LOG_INFO, f"uav{i}: re-uploaded: {why[i]}")
    else:
        ok = [i for i in range(N) if i not in ex.failed]
        n = sum(1 for i in ok for it in missions[i] if it.kind != "home")
        ex.event(LOG_INFO, f"missions uploaded and verified: {n} items on {len(ok)} UAVs")
    return held


def _fail_vehicles(gs: gcs.GroundStation, ex: Monitor, errors: dict[int, str]) -> None:
    """Leave each vehicle of ``errors`` on the ground; :class:`gcs.LinkError` when none is left."""
    for i, err in sorted(errors.items()):
        _leave_on_ground(ex, i, err)
    if errors and len(ex.failed) == len(gs.links):
        i = min(errors)
        raise gcs.LinkError(f"vehicle {i} (udp {gs.links[i].host}:{gs.links[i].port}): {errors[i]}")


def _link_record(lk: gcs.Link) -> dict[str, Any]:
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


def _leave_on_ground(ex: Monitor, i: int, why: str) -> None:
    """Vehicle ``i`` failed (its link or itself): it is reported and left out of the day, on the ground
    where it is; the rest of the fleet flies (the summary says which hours lost service by it)."""
    ex.failed[i] = why  # its items stay in the summary, not reached (live and in a replay)
    ex.event(LOG_ERROR, f"uav{i}: left on the ground: {why}", kind="vehicle_failure")
    if ex.deviations is not None:  # forecast (with --replan: re-plan) the day without it
        ex.deviations.vehicle_lost(i, (ex.clock.now_ns() - ex.clock.epoch_ns) / 1e9)


def _start(gs, ex: Monitor, missions, cfg: RunConfig, held: list[bool], vehicles: Vehicles) -> None:
    """Every UAV's start sequence at once (its dialect's); the embedded twin's clock waits for all."""
    fc = vehicles.clock
    if fc is not None and fc.is_max:
        # the first MISSION_START resumes the clock: hold it at 00:00 until every UAV has started
        fc.set_limit(0.0)
        vehicles.sync()  # a twin in another process has applied the limit
    jobs = {}
    for lk, m in zip(gs.links, missions, strict=True):
        i = lk.index
        # a UAV that stays on the ground all day has no mission; attached, one that flies it goes on
        if not m or i in ex.failed or (cfg.attach and held[i] and ex.mode[i] in ("AUTO.MISSION", "AUTO")):
            continue
        first = ex.current[i] if cfg.attach else first_item(ex.dialects[i], m)
        jobs[i] = start_job(lk, ex.dialects[i], m, first)
    errors = run_jobs(gs, jobs, deadline_s=60.0)
    again = {}
    for i, err in errors.items():  # a lost ack on a lossy link: the vehicle may have started anyway
        if err and "not acknowledged" in err and cfg.link.upload_attempts > 1:
            gs.links[i].retried(f"mission start repeated ({err})")
            again[i] = start_job(
                gs.links[i], ex.dialects[i], missions[i], first_item(ex.dialects[i], missions[i])
            )
    errors.update(run_jobs(gs, again, deadline_s=60.0))
    _fail_vehicles(gs, ex, {i: f"mission not started ({err})" for i, err in errors.items() if err})
    if fc is not None:
        fc.resume()  # also when no UAV has a mission (nothing was started)
    ex.event(LOG_INFO, "mission started on every UAV")


def run_plan(
    plan: Plan,
    out: str | Path,
    config: RunConfig | None = None,
    *,
    stop: StopRequest | None = None,
    replanner: Replanner | None = None,
) -> RunResult:
    """Fly ``plan``'s day (or its window) as ``config`` says; write the MCAP log at ``out`` and
    ``summary.json`` beside it.  ``stop``: set it to end the day early, cleanly; ``replanner``
    (:data:`twin.model.forecast.Replanner`): re-plan the rest of the day when the measured state breaks it.

    Raises :class:`UavTwinError` (one line) for bad input: a fleet that does not fit, a port in
    use, a vehicle that never answers or is not ready, an autopilot uav-twin cannot fly, a mission the
    vehicle refuses, a SITL build that is missing or does not start.  The log is then closed and
    readable, no summary is written, and every vehicle uav-twin started is stopped.
    """
    cfg = config or RunConfig()
    out = Path(out)
    wall0 = time.monotonic()
    cfg.check_plan(plan)
    window = flown_window(plan, cfg)
    epoch_ns = window.epoch_ns
    if out.exists() and out.is_dir():
        raise UavTwinError(f"--out {out}: is a folder; give a file name such as {out / 'day.mcap'}")
    spath = summary_path(out)
    sitl = fleet = log = gs = None
    warnings: list[str] = []
    try:
        sitl = _start_sitl(plan, cfg, window.start_s)
        gs = _open_links(plan, cfg, sitl)
        with contextlib.suppress(FileNotFoundError):
            old = json.loads(spath.read_text()) if spath.exists() else None
            if old and old.get("log") == out.name:
                spath.unlink()  # the log it summarised is being replaced
        try:
            log = McapLog(out, flush_every_s=cfg.output.flush_every_s)
        except Exception as err:
            raise UavTwinError(f"--out {out}: cannot write the log ({err})") from None
        _write_header(log, plan, epoch_ns)
        if cfg.starts_twin:
            twin_wh = None if window.twin_wh is None else list(window.twin_wh)
            fleet = start_fleet(plan, cfg, window.start_s, twin_wh)
        vehicles: Vehicles = sitl or fleet or ConnectedVehicles()
        ex = _monitor(gs, plan, log, cfg, warnings, vehicles, window, stop, replanner)
        _bring_up(gs, ex, plan, cfg, vehicles)
        missions = _make_missions(ex, plan, window)
        ex.begin(missions, window.end_s)
        _begin_shadows(ex, plan, window)
        _write_run(log, ex, missions, cfg, window)
        ex.run_unplugs(window.start_s)  # an unplug at the day's start hits the upload
        held = _upload(gs, ex, missions, cfg)
        _start(gs, ex, missions, cfg, held, vehicles)
        stopped = ex.fly(gs, window.end_s)
        if stopped:
            _stop_vehicles(gs, ex, cfg.on_stop)
        if vehicles.set_muted(True):  # the twin stops sending: drain what is on the way, then count
            quiet_end = time.monotonic() + 0.15
            while time.monotonic() < quiet_end:
                gs.poll(0.02)
        summary = _summary(ex, gs, plan, cfg, window, out, wall0, stopped, vehicles)
        return _finish(summary, log, out, spath, cfg, wall0, warnings)
    except BaseException as err:
        if log is not None and not log.closed:
            with contextlib.suppress(Exception):
                msg = str(err) if isinstance(err, UavTwinError) else f"aborted: {type(err).__name__}"
                log.event(LOG_ERROR, msg, epoch_ns)
            with contextlib.suppress(Exception):
                log.close()
        raise
    finally:
        for started in (fleet, sitl):
            if started is not None:
                with contextlib.suppress(Exception):
                    started.stop()
        if gs is not None:
            gs.close()
        if log is not None and not log.closed:
            log.close()


def _monitor(
    gs: gcs.GroundStation, plan: Plan, log: McapLog, cfg: RunConfig, warnings: list[str], vehicles: Vehicles,
    window: Window, stop: StopRequest | None, replanner: Replanner | None,
) -> Monitor:  # fmt: skip
    """The run's monitor, its vehicles' clocks, wired to every link."""
    clock = VehicleClocks(window.epoch_ns, plan.n_uavs, window.start_s, cfg.attach, window.latest_s)
    ex = Monitor(plan, log, clock, cfg, warnings, vehicles, window.start_wh, stop=stop, replanner=replanner)
    gs.on_message = ex.on_message
    for lk in gs.links:
        lk.on_retry = ex.on_retry
        lk.timeout_s = cfg.link.protocol_timeout_s
    return ex


def _finish(
    summary: dict[str, Any], log: McapLog, out: Path, spath: Path, cfg: RunConfig, wall0: float, warnings
) -> RunResult:
    """The summary into the log (closed) and beside it, printed; the run's result."""
    log.metadata("summary", {"json": json.dumps(summary)})
    log.close()
    atomic_write_text(spath, json.dumps(summary, indent=1) + "\n")
    if cfg.output.print_summary and not cfg.output.quiet:
        print(format_summary(summary))
        print(f"log: {out} ({out.stat().st_size / 1e6:.1f} MB, {log.messages} messages); summary: {spath}")
    return RunResult(
        summary=summary,
        log_path=out,
        summary_path=spath,
        messages=log.messages,
        wall_s=time.monotonic() - wall0,
        warnings=warnings,
        mcap_bytes=out.stat().st_size,
    )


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


def _summary(
    ex: Monitor, gs, plan: Plan, cfg: RunConfig, day: Window, out: Path, wall0, stopped, vehicles: Vehicles
):
    """The summary document: the day's (:meth:`DaySummary.result`) and the run's block."""
    summary = ex.summary.result()
    summary["log"] = out.name
    summary["run"] = {
        "speed": "max" if cfg.speed is None else cfg.speed,
        "wall_s": round(time.monotonic() - wall0, 3),
        "messages_logged": ex.log.messages,
        "mavlink_messages": ex.rx,
        "warnings": len(ex.warnings),
        "connect": list(cfg.connect or []),
        "sitl": cfg.sitl.autopilot,
        "autopilots": [d.name for d in ex.dialects],
        "window": {"first_hour": day.first_hour, "start_s": round(day.start_s, 3), "end_s": day.end_s},
        "params": [[[n, a, round(r, 6)] for n, a, r in ps] for ps in ex.params],
        "bad_frames": sum(lk.bad[0] for lk in gs.links),
        "attached": bool(cfg.attach),
        "signed": cfg.link.signing_key is not None,
        "restarts": {
            "total": sum(lk.restarts for lk in gs.links),
            "per_uav": [lk.restarts for lk in gs.links],
        },
        "links": [_link_record(lk) for lk in gs.links],
        "retries": {
            "total": sum(lk.retries for lk in gs.links),
            "per_uav": [lk.retries for lk in gs.links],
            "items_inferred": sum(ex.summary.inferred),
        },
        "vehicle_failures": vehicle_failures(ex.failed, summary, plan),
        "missions_uploaded": ex.jobs.uploads,
        "missions_lost": ex.jobs.missions_lost,
        "silences": ex.silences,
    }
    faults = cfg.faults
    if faults.link is not None or faults.vehicle or faults.unplugs:
        summary["run"]["faults"] = {
            "link": None if faults.link is None else dict(vars(faults.link)),
            "faulty_uavs": None if faults.faulty_uavs is None else sorted(faults.faulty_uavs),
            "vehicle": [[f.uav, f.at_s, f.kind, f.value] for f in faults.vehicle],
            "unplugs": [list(u) for u in faults.unplugs],
        }
    dev = ex.deviations
    if dev is not None and (dev.forecasts or dev.replans):
        summary["deviation"] = {
            "forecasts": dev.forecasts,
            "replans": dev.replans,
            "planned": dev.planned_outcome,
        }
    if stopped:
        summary["run"]["stopped"] = {
            "signal": stopped,
            "at_h": round((ex.clock.now_ns() - ex.clock.epoch_ns) / 3.6e12, 4),
            "on_stop": cfg.on_stop,
        }
    with contextlib.suppress(Exception):  # a twin that stopped answering is not counted
        summary["run"].update(vehicles.record(ex.rx))
    return summary


def _held_missions(gs: gcs.GroundStation, ex: Monitor, missions: list[list[MissionItem]]) -> list[str | None]:
    """Attach: per vehicle None when it already holds its mission (downloaded and compared by
    meaning), else why not."""
    downs = [gcs.Download(link=lk) for lk in gs.links]
    gs.run_all(downs)
    return [
        d.error or ex.dialects[d.link.index].first_difference(m, d.items)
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
                link=lk, command=M.MAV_CMD_DO_SET_MODE, params=ex.dialects[lk.index].hold_mode, retries=2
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


def _write_header(log: McapLog, plan: Plan, epoch_ns: int) -> None:
    plan_json = json.dumps(plan.to_dict())
    scen_json = json.dumps(plan.scenario.to_dict())
    log.metadata("plan", {"json": plan_json, "n_uavs": str(plan.n_uavs), "n_hours": str(plan.n_hours)})
    log.metadata("scenario", {"json": scen_json})
    log.attach("plan.json", "application/json", plan_json.encode(), epoch_ns)
    log.attach("scenario.json", "application/json", scen_json.encode(), epoch_ns)
    log.flush()


def _write_run(log: McapLog, ex: Monitor, missions: list[list[MissionItem]], cfg: RunConfig, day) -> None:
    """The run's metadata, once the missions are made: what replay needs to summarise the same day
    (which also begins here: what was logged before is in an earlier chunk)."""
    log.flush()
    log.metadata(
        "run",
        {
            "speed": "max" if cfg.speed is None else str(cfg.speed),
            "connect": " ".join(cfg.connect or []),
            "sitl": cfg.sitl.autopilot or "",
            "started_utc": dt.datetime.now(dt.UTC).isoformat(),
            "autopilots": json.dumps([d.name for d in ex.dialects]),
            "window": json.dumps({"first_hour": day.first_hour, "start_s": day.start_s, "end_s": day.end_s}),
            "shadow": json.dumps([sh is not None for sh in ex.shadows]),
            "missions": json.dumps([[it.to_dict() for it in m] for m in missions]),
        },
    )
    log.flush()
