"""Fly a plan's day: bring the vehicles up, missions up, start, watch every vehicle, log everything.

:func:`run_plan` is ``uav-twin run``.  It listens on one UDP endpoint per UAV and starts the
vehicles (:mod:`missions.vehicles`): the embedded twin (:mod:`missions.twinproc`, paused at 00:00), one
SITL autopilot per UAV (:mod:`missions.sitl`), or none when ``connect`` names vehicles that already
run.  It brings them up each in its own autopilot's dialect (:mod:`missions.launch`,
:mod:`missions.dialects`: which autopilot, ready to fly, telemetry, parameters), makes each UAV's
mission for its autopilot, uploads them all concurrently (read back and compared by meaning), starts
them, and then, until the end of the flown window (:mod:`missions.window`), logs every MAVLink message
to the MCAP log (:mod:`missions.mcaplog`) and watches the day against the plan's prediction
(:mod:`missions.watch`, :mod:`missions.dayloop`).  The summary (:mod:`missions.summary`) is fed the
exact dicts that go into the log, so ``uav-twin replay`` reproduces it.  With ``--gcs-out`` every
vehicle's datagrams are also mirrored to a ground station (:mod:`missions.gcs_mirror`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uav_twin.missions import gcs
from uav_twin.missions.config import RunConfig, StopRequest
from uav_twin.missions.dayloop import DayLoop, Unplugs
from uav_twin.missions.dialects import uav_mission
from uav_twin.missions.gcs_mirror import open_mirror
from uav_twin.missions.items import MissionItem
from uav_twin.missions.launch import Params, bring_up, start, upload
from uav_twin.missions.mcaplog import McapLog
from uav_twin.missions.plan import Plan
from uav_twin.missions.record import summary_document, write_header, write_run
from uav_twin.missions.summary import LOG_ERROR, LOG_INFO, LOG_WARN, format_summary, summary_path
from uav_twin.missions.twinproc import start_fleet
from uav_twin.missions.vehicles import ConnectedVehicles
from uav_twin.missions.watch import DayWatch, Watch, watch_day, watch_links
from uav_twin.missions.window import Window, flown_window
from uav_twin.twin.emulator.ports import client_port
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.io import atomic_write_text

if TYPE_CHECKING:
    from uav_twin.missions.sitl import SitlFleet
    from uav_twin.twin.model.forecast import Replanner
    from uav_twin.twin.model.scenario import Scenario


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
    return [("127.0.0.1", client_port(cfg.base_port, i, cfg.avoid_ports)) for i in range(plan.n_uavs)]


def _start_sitl(plan: Plan, cfg: RunConfig, window: Window) -> SitlFleet | None:
    """One SITL vehicle per UAV at its home at the window's speed-up, its clock at the window's
    start, or None."""
    if not cfg.sitl.autopilot:
        return None
    from uav_twin.missions.sitl import sitl_fleet

    sc = cfg.sitl
    return sitl_fleet(
        plan,
        sc.autopilot,
        sc.dir,
        window.sitl_speed,
        window.start_s,
        cfg.base_port,
        sitl_bin=sc.bin,
        sitl_params=sc.params,
        avoid=cfg.avoid_ports,
        nice=sc.nice,
    ).__enter__()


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


def _open_log(out: Path, spath: Path, cfg: RunConfig, plan: Plan, window: Window) -> McapLog:
    """The MCAP log at ``out`` with the plan's header (a summary beside it of the log it replaces goes)."""
    with contextlib.suppress(FileNotFoundError):
        old = json.loads(spath.read_text()) if spath.exists() else None
        if old and old.get("log") == out.name:
            spath.unlink()  # the log it summarised is being replaced
    try:
        log = McapLog(out, flush_every_s=cfg.output.flush_every_s)
    except Exception as err:
        raise UavTwinError(f"--out {out}: cannot write the log ({err})") from None
    write_header(log, plan, window.epoch_ns)
    return log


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
    if out.exists() and out.is_dir():
        raise UavTwinError(f"--out {out}: is a folder; give a file name such as {out / 'day.mcap'}")
    spath = summary_path(out)
    sitl = fleet = log = gs = mirror = None
    warnings: list[str] = []
    try:
        mirror = open_mirror(cfg.link.gcs_out_address, cfg.link.gcs_control)
        sitl = _start_sitl(plan, cfg, window)
        gs = _open_links(plan, cfg, sitl)
        log = _open_log(out, spath, cfg, plan, window)
        if cfg.starts_twin:
            fleet = start_fleet(
                plan, cfg, window.start_s, None if window.twin_wh is None else list(window.twin_wh)
            )
        w = watch_links(gs, plan, log, cfg, window, sitl or fleet or ConnectedVehicles(), warnings)
        if mirror is not None:
            mirror.attach(gs, w.events)
        day, stopped, params = _fly(gs, w, plan, cfg, window, stop, replanner)
        if mirror is not None:
            mirror.report()
        summary = summary_document(w, day, gs, plan, cfg, window, out.name, wall0, stopped, params)
        return _finish(summary, log, out, spath, cfg, wall0, warnings)
    except BaseException as err:
        if log is not None and not log.closed:
            with contextlib.suppress(Exception):
                msg = str(err) if isinstance(err, UavTwinError) else f"aborted: {type(err).__name__}"
                log.event(LOG_ERROR, msg, window.epoch_ns)
            with contextlib.suppress(Exception):
                log.close()
        raise
    finally:
        for started in (fleet, sitl):
            if started is not None:
                with contextlib.suppress(Exception):
                    started.stop()
        for sock in (gs, mirror):
            if sock is not None:
                sock.close()
        if log is not None and not log.closed:
            log.close()


def _fly(
    gs: gcs.GroundStation,
    w: Watch,
    plan: Plan,
    cfg: RunConfig,
    window: Window,
    stop: StopRequest | None,
    replanner: Replanner | None,
) -> tuple[DayWatch, str | None, Params]:
    """Bring-up, missions, upload, start, the day; returns the day's watch, the stop's reason (or
    None) and the parameters set."""
    params, shadow = bring_up(gs, w, plan, cfg, window)
    missions = _make_missions(w, plan, window)
    day = watch_day(w, plan, missions, window, replanner, cfg.energy_tol_frac)
    _begin_shadows(w, day, plan, shadow, window, cfg.energy_model)
    write_run(w.router.log, w, missions, cfg, window)
    unplugs = Unplugs(cfg.faults.unplugs, w.vehicles, w.events)
    unplugs.run(window.start_s)  # an unplug at the day's start hits the upload
    held = upload(gs, w, day, missions, cfg)
    start(gs, w, day, missions, cfg, held)
    stopped = DayLoop(gs, w, day, cfg, window.end_s, unplugs, stop).fly()
    if stopped:
        _stop_vehicles(gs, w, cfg.on_stop)
    if w.vehicles.set_muted(True):  # the twin stops sending: drain what is on the way, then count
        quiet_end = time.monotonic() + 0.15
        while time.monotonic() < quiet_end:
            gs.poll(0.02)
    return day, stopped, params


def _make_missions(w: Watch, plan: Plan, window: Window) -> list[list[MissionItem]]:
    """Each vehicle's mission for its dialect, on its clock, for the flown ``window``."""
    clock = w.clock
    late = [i for i in range(plan.n_uavs) if window.late(clock.plan_s(i))]
    if late:
        w.events.event(
            LOG_WARN, f"uav{late[0]}: the bring-up took longer than allowed: its first moves may be late"
        )
    return [
        uav_mission(
            plan, i, st.dialect, window.first_hour, window.last_hour, window.start_s, clock.shift_ns[i] / 1e9
        )
        for i, st in enumerate(w.states)
    ]


def _begin_shadows(
    w: Watch, day: DayWatch, plan: Plan, wanted: list[bool], window: Window, model: Scenario | None
) -> None:
    """The energy shadows of the vehicles that report no battery (with ``model``, the run's energy
    model: of every vehicle, on its airframe): from the plan's battery at the window's first hour (the
    prediction's)."""
    fh = window.first_hour
    start = plan.start_batteries()
    pred = day.summary.pred_batt
    every = [True] * len(wanted) if model is not None else wanted
    e0 = [(float(pred[fh - 1][i]) if fh else start[i]) if want else None for i, want in enumerate(every)]
    shadow_model = None if model is None else dataclasses.replace(plan.scenario, airframe=model.airframe)
    own = [not want for want in wanted]
    w.tracker.begin_shadows(e0, fh * 3600.0, window.end_s, shadow_model, own)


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


def _stop_vehicles(gs: gcs.GroundStation, w: Watch, on_stop: str) -> None:
    """End of a stopped day: every UAV lands where it is, or holds (PX4 AUTO.LOITER)."""
    M = gcs.mavlink
    if on_stop == "land":
        land = (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan)
        cmds = [gcs.Command(link=lk, command=M.MAV_CMD_NAV_LAND, params=land, retries=2) for lk in gs.links]
    else:
        cmds = [
            gcs.Command(
                link=lk, command=M.MAV_CMD_DO_SET_MODE, params=w.states[lk.index].dialect.hold_mode, retries=2
            )
            for lk in gs.links
        ]
    gs.run_all(cmds, deadline_s=15.0)
    what = "land" if on_stop == "land" else "hold"
    for c in cmds:
        if c.error:
            w.events.event(LOG_WARN, f"uav{c.link.index}: told to {what}: {c.error}", kind="stop")
        else:
            w.events.event(LOG_INFO, f"uav{c.link.index}: told to {what}: accepted")
