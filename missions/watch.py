"""The parts that watch a run's vehicles, each owning what it tracks, wired to the ground station.

From the first message on (:func:`watch_links`): the vehicles' state (:class:`missions.tracking.Tracker`),
the log's views (:class:`missions.views.LogViews`), the silence watch and the per-link jobs.  Once the
day's missions are made (:func:`watch_day`): the summary feed, the hour gate and the deviation watch
join them, each message's handlers in the order the day needs (:func:`route_table`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from uav_twin.missions import gcs
from uav_twin.missions.clocks import VehicleClocks
from uav_twin.missions.deviation import DeviationWatch
from uav_twin.missions.events import RunEvents
from uav_twin.missions.feed import SummaryFeed
from uav_twin.missions.gates import HourGate
from uav_twin.missions.items import MissionItem
from uav_twin.missions.mcaplog import McapLog
from uav_twin.missions.plan import Plan
from uav_twin.missions.routing import MessageRouter, Table
from uav_twin.missions.silence import SilenceWatch
from uav_twin.missions.summary import DaySummary
from uav_twin.missions.tracking import Tracker, VehicleState
from uav_twin.missions.uploads import UploadJobs
from uav_twin.missions.vehicles import Vehicles
from uav_twin.missions.views import LogViews
from uav_twin.missions.window import Window

if TYPE_CHECKING:
    from uav_twin.missions.config import RunConfig
    from uav_twin.twin.model.forecast import Replanner


@dataclass(frozen=True)
class Watch:
    """What watches the run's vehicles from their first message on."""

    clock: VehicleClocks
    events: RunEvents
    router: MessageRouter
    tracker: Tracker
    views: LogViews
    silence: SilenceWatch
    jobs: UploadJobs
    vehicles: Vehicles
    failed: dict[int, str] = field(default_factory=dict)  # vehicles left out of the day: why

    @property
    def states(self) -> list[VehicleState]:
        return self.tracker.states


@dataclass(frozen=True)
class DayWatch:
    """What watches the day against the plan once its missions are made."""

    summary: DaySummary
    feed: SummaryFeed
    gate: HourGate
    deviation: DeviationWatch


def watch_links(
    gs: gcs.GroundStation,
    plan: Plan,
    log: McapLog,
    cfg: RunConfig,
    window: Window,
    vehicles: Vehicles,
    warnings: list[str],
) -> Watch:
    """The run's watch, its vehicles' clocks, wired to every link of ``gs``."""
    clock = VehicleClocks(window.epoch_ns, plan.n_uavs, window.start_s, cfg.attach, window.latest_s)
    events = RunEvents(log, clock, warnings, cfg.output.quiet)
    router = MessageRouter(clock, log)
    tracker = Tracker(plan.n_uavs, plan.scenario, clock, events, router.publish)
    out = cfg.output
    views = LogViews(plan, log, clock, tracker.states, out.location_every_s, out.scene_every_s)
    jobs = UploadJobs(gs.links, tracker.states, events, cfg.link)
    silence = SilenceWatch(tracker.states, clock, events, jobs, cfg.link.silent_s)
    w = Watch(clock, events, router, tracker, views, silence, jobs, vehicles)
    router.route(route_table(w))
    gs.on_message = router.on_message
    for lk in gs.links:
        lk.on_retry = views.retry
        lk.timeout_s = cfg.link.protocol_timeout_s
    return w


def watch_day(
    w: Watch,
    plan: Plan,
    missions: list[list[MissionItem]],
    window: Window,
    replanner: Replanner | None,
    energy_tol_frac: float = 0.10,
) -> DayWatch:
    """The day's missions are known (made for each vehicle's dialect): the summary, its feed, the hour
    gate and the deviation watch (``energy_tol_frac``: RunConfig's) start."""
    summary = DaySummary(plan, missions, end_s=window.end_s, first_hour=window.first_hour)
    w.jobs.begin(summary)
    feed = SummaryFeed(summary, w.clock, w.events)
    gate = HourGate(summary, w.clock, w.states, w.silence, w.events)
    dev = DeviationWatch(
        plan, summary, w.clock, w.events, w.states, w.silence, w.jobs, replanner, energy_tol_frac
    )
    day = DayWatch(summary, feed, gate, dev)
    w.router.route(route_table(w, day))
    return day


def route_table(w: Watch, day: DayWatch | None = None) -> Table:
    """Each message name's handlers, in order: the summary is fed first, a MISSION_CURRENT reaches the
    hour gate before the vehicle's state takes it, a position moves the views before the energy shadow."""
    tr, views, silence = w.tracker, w.views, w.silence
    fed: Table = {} if day is None else day.feed.table()

    def first(name: str) -> list:
        return list(fed.get(name, ()))

    table: Table = {
        "GLOBAL_POSITION_INT": [*first("GLOBAL_POSITION_INT"), tr.position, views.position, tr.shadow],
        "EXTENDED_SYS_STATE": [*first("EXTENDED_SYS_STATE"), tr.landed],
        "MISSION_ITEM_REACHED": first("MISSION_ITEM_REACHED"),
        "MISSION_CURRENT": [*first("MISSION_CURRENT"), tr.current],
        "NAMED_VALUE_FLOAT": [*first("NAMED_VALUE_FLOAT"), tr.named_value],
        "BATTERY_STATUS": [*first("BATTERY_STATUS"), tr.battery_status],
        "SYS_STATUS": [tr.sys_status],
        "TWIN_BATTERY": [views.shadow_battery, *first("TWIN_BATTERY")],
        "HEARTBEAT": [tr.heartbeat_seen, silence.heartbeat, tr.heartbeat],
        "ATTITUDE": [views.attitude],
        "HOME_POSITION": [tr.home],
        "GPS_RAW_INT": [tr.gps],
        "EKF_STATUS_REPORT": [tr.ekf],
        "STATUSTEXT": [w.events.statustext],
    }
    if day is not None:
        table["MISSION_ITEM_REACHED"].append(day.feed.reached)
        table["MISSION_CURRENT"].insert(-1, day.gate.current)
        table["NAMED_VALUE_FLOAT"].append(day.deviation.named_value)
        table["BATTERY_STATUS"].append(day.deviation.battery_status)
        table["TWIN_BATTERY"].append(day.deviation.energy)
    return {name: hs for name, hs in table.items() if hs}
