"""Before the day flies: every vehicle brought up in its autopilot's dialect, its mission uploaded and
started, all vehicles at once; a vehicle that fails any step is left on the ground while the others
fly (:func:`leave_on_ground`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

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
from uav_twin.missions.dialects import Dialect, flown_by_twin
from uav_twin.missions.fleetcheck import check_fleet
from uav_twin.missions.items import MissionItem
from uav_twin.missions.plan import Plan
from uav_twin.missions.summary import LOG_ERROR, LOG_INFO
from uav_twin.twin.model.errors import UavTwinError

if TYPE_CHECKING:
    from uav_twin.missions.config import RunConfig
    from uav_twin.missions.watch import DayWatch, Watch
    from uav_twin.missions.window import Window

#: (name, asked, read back) of every parameter set, per vehicle
Params = list[list[tuple[str, float, float]]]


def leave_on_ground(w: Watch, i: int, why: str, day: DayWatch | None = None) -> None:
    """Vehicle ``i`` failed (its link or itself): it is reported and left out of the day, on the ground
    where it is; the rest of the fleet flies (the summary says which hours lost service by it)."""
    w.failed[i] = why  # its items stay in the summary, not reached (live and in a replay)
    w.events.event(LOG_ERROR, f"uav{i}: left on the ground: {why}", kind="vehicle_failure")
    if day is not None:  # forecast (with a re-planner: re-plan) the day without it
        day.deviation.vehicle_lost(i, (w.clock.now_ns() - w.clock.epoch_ns) / 1e9)


def fail_vehicles(
    gs: gcs.GroundStation, w: Watch, errors: dict[int, str], day: DayWatch | None = None
) -> None:
    """Leave each vehicle of ``errors`` on the ground; :class:`gcs.LinkError` when none is left."""
    for i, err in sorted(errors.items()):
        leave_on_ground(w, i, err, day)
    if errors and len(w.failed) == len(gs.links):
        i = min(errors)
        raise gcs.LinkError(f"vehicle {i} (udp {gs.links[i].host}:{gs.links[i].port}): {errors[i]}")


def _wait_heartbeats(gs: gcs.GroundStation, w: Watch, cfg: RunConfig) -> None:
    """Every vehicle's first HEARTBEAT; one that never answers is left on the ground while the others
    fly (all silent, or attaching: one line, a link failure)."""
    timeout_s = cfg.link.answer_timeout_s
    silent = gs.wait_heartbeats(timeout_s)
    if w.vehicles.dead():
        raise UavTwinError(w.vehicles.dead()[0])  # the build would not run: bad input
    if silent and len(silent) < len(gs.links) and not cfg.attach:
        for lk in silent:
            leave_on_ground(w, lk.index, f"never answered: no HEARTBEAT in {timeout_s:g} s")
            w.silence.never_answered(lk.index)  # the day's clock follows the others
        return
    if silent:
        lk = silent[0]
        more = f" (and {len(silent) - 1} more)" if len(silent) > 1 else ""
        raise gcs.LinkError(
            f"vehicle {lk.index} (udp {lk.host}:{lk.port}) never answered: no HEARTBEAT in "
            f"{timeout_s:g} s{more}"
        )


def _streams(lk: gcs.Link, d: Dialect, shadow: bool):
    yield from stream_job(lk, d, ready=True)
    if shadow:
        yield from stream_job(lk, d)
    return None


def bring_up(
    gs: gcs.GroundStation, w: Watch, plan: Plan, cfg: RunConfig, window: Window
) -> tuple[Params, list[bool]]:
    """Autopilots, readiness, the fleet check, telemetry and parameters, every vehicle at once.
    Returns the parameters set and which vehicles want the energy shadow (they report no battery)."""
    _wait_heartbeats(gs, w, cfg)
    dialects = identify(gs, skip=set(w.failed))
    if not cfg.connect and not cfg.sitl.autopilot:  # the embedded twin: expect the timing it flies
        dialects = [flown_by_twin(d, cfg.twin.timing) for d in dialects]
    w.tracker.set_dialects(dialects)
    # a vehicle that reports no battery energy of its own gets the energy shadow and its telemetry,
    # asked for (and the rest turned down) at once; every vehicle what tells when it may fly
    own = own_battery(gs, w.states, w.failed)
    live = [i for i in range(plan.n_uavs) if i not in w.failed]
    run_jobs(gs, {i: _streams(gs.links[i], dialects[i], not own[i]) for i in live}, deadline_s=30.0)
    fail_vehicles(gs, w, wait_ready(gs, w.states, w.failed, cfg.sitl.ready_timeout_s))
    check_fleet(gs, w.states, plan, window.start_wh, cfg.attach, w.events)
    params: Params = [[] for _ in range(plan.n_uavs)]
    live = [i for i in live if i not in w.failed]
    jobs = {i: param_job(gs.links[i], dialects[i], plan.scenario, params[i]) for i in live}
    fail_vehicles(gs, w, {i: err for i, err in run_jobs(gs, jobs, deadline_s=300.0).items() if err})
    w.events.event(
        LOG_INFO, "vehicles ready: " + ", ".join(f"uav{i} {d.name}" for i, d in enumerate(dialects))
    )
    return params, [not b for b in own]


def _held_missions(gs: gcs.GroundStation, w: Watch, missions: list[list[MissionItem]]) -> list[str | None]:
    """Attach: per vehicle None when it already holds its mission (downloaded and compared by
    meaning), else why not."""
    downs = [gcs.Download(link=lk) for lk in gs.links]
    gs.run_all(downs)
    return [
        d.error or w.states[d.link.index].dialect.first_difference(m, d.items)
        for d, m in zip(downs, missions, strict=True)
    ]


def upload(
    gs: gcs.GroundStation, w: Watch, day: DayWatch, missions: list[list[MissionItem]], cfg: RunConfig
) -> list[bool]:
    """Every mission up at once, read back and compared by meaning (attached: only those the vehicles
    do not hold); returns which vehicles held theirs."""
    N = len(missions)
    why = _held_missions(gs, w, missions) if cfg.attach else ["not attached"] * N
    held = [y is None for y in why]
    todo = [i for i in range(N) if not held[i] and i not in w.failed]
    if todo:
        sub = gcs.GroundStation([gs.links[i] for i in todo])
        sub.on_message = gs.on_message
        cmp = [w.states[i].dialect.first_difference for i in todo]
        link = cfg.link
        errors = gcs.upload_and_verify(
            sub, [missions[i] for i in todo], link.upload_attempts, cmp, link.upload_deadline_s
        )
        lost = {i: f"mission not uploaded ({e})" for i, e in zip(todo, errors, strict=True) if e}
        fail_vehicles(gs, w, lost, day)
    if cfg.attach:
        w.events.event(LOG_INFO, f"attached: {sum(held)} UAV(s) hold their mission, {len(todo)} re-uploaded")
        for i in todo:
            w.events.event(LOG_INFO, f"uav{i}: re-uploaded: {why[i]}")
    else:
        ok = [i for i in range(N) if i not in w.failed]
        n = sum(1 for i in ok for it in missions[i] if it.kind != "home")
        w.events.event(LOG_INFO, f"missions uploaded and verified: {n} items on {len(ok)} UAVs")
    return held


def start(
    gs: gcs.GroundStation,
    w: Watch,
    day: DayWatch,
    missions: list[list[MissionItem]],
    cfg: RunConfig,
    held: list[bool],
) -> None:
    """Every UAV's start sequence at once (its dialect's); the embedded twin's clock waits for all."""
    fc = w.vehicles.clock
    if fc is not None and fc.is_max:
        # the first MISSION_START resumes the clock: hold it at 00:00 until every UAV has started
        fc.set_limit(0.0)
        w.vehicles.sync()  # a twin in another process has applied the limit
    jobs = {}
    for lk, m in zip(gs.links, missions, strict=True):
        i = lk.index
        st = w.states[i]
        # a UAV that stays on the ground all day has no mission; attached, one that flies it goes on
        if not m or i in w.failed or (cfg.attach and held[i] and st.in_mission):
            continue
        jobs[i] = start_job(lk, st.dialect, m, st.current if cfg.attach else first_item(st.dialect, m))
    errors = run_jobs(gs, jobs, deadline_s=60.0)
    again = {}
    for i, err in errors.items():  # a lost ack on a lossy link: the vehicle may have started anyway
        if err and "not acknowledged" in err and cfg.link.upload_attempts > 1:
            gs.links[i].retried(f"mission start repeated ({err})")
            d = w.states[i].dialect
            again[i] = start_job(gs.links[i], d, missions[i], first_item(d, missions[i]))
    errors.update(run_jobs(gs, again, deadline_s=60.0))
    fail_vehicles(gs, w, {i: f"mission not started ({err})" for i, err in errors.items() if err}, day)
    if fc is not None:
        fc.resume()  # also when no UAV has a mission (nothing was started)
    w.events.event(LOG_INFO, "mission started on every UAV")
