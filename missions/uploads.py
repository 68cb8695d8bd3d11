"""Per-link jobs beside the flown day: a vehicle back from a silence (does it still hold its mission?),
a new mission after a re-plan.  Each job is a generator of protocol transactions
(:mod:`missions.gcs`); a link runs one transaction at a time, the others go on meanwhile."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from uav_twin.missions import gcs
from uav_twin.missions.bringup import restart_job
from uav_twin.missions.config import LinkConfig
from uav_twin.missions.events import RunEvents
from uav_twin.missions.items import HOME, MissionItem
from uav_twin.missions.summary import LOG_ERROR, LOG_INFO, LOG_WARN, DaySummary
from uav_twin.missions.tracking import VehicleState


class UploadJobs:
    """The jobs of every link (``links``), advanced by :meth:`run` from the day's poll loop; the
    vehicles' dialects, modes and current items are read from ``states``."""

    def __init__(self, links: list[gcs.Link], states: list[VehicleState], events: RunEvents, cfg: LinkConfig):
        self.links, self.states, self.events, self.cfg = links, states, events, cfg
        self.summary: DaySummary | None = None  # the day's missions, once they are made (:meth:`begin`)
        self.queues: dict[int, list[Any]] = {}  # per link: generators yielding transactions, run in turn
        self._tx: dict[int, Any] = {}
        self.uploads = 0  # missions uploaded during the day (re-plans, a vehicle that lost its mission)
        self.missions_lost = 0  # a vehicle that came back without the mission it held

    def __bool__(self) -> bool:
        return bool(self.queues)

    def begin(self, summary: DaySummary) -> None:
        """The day's missions are made: what a vehicle back from a silence must hold."""
        self.summary = summary

    def add(self, i: int, job: Any) -> None:
        """Queue ``job`` (a generator of transactions) on link ``i``."""
        self.queues.setdefault(i, []).append(job)

    def run(self, gs: gcs.GroundStation) -> None:
        """Advance the per-link jobs (generators of transactions; each link runs one at a time)."""
        for i in list(self.queues):
            tx = self._tx.get(i)
            if tx is not None and not tx.done:
                continue
            queue_ = self.queues[i]
            while queue_:
                try:
                    tx = queue_[0].send(None) if tx is not None else next(queue_[0])
                except StopIteration:
                    queue_.pop(0)
                    tx = None
                    continue
                gs.begin(tx)
                self._tx[i] = tx
                break
            else:
                self._tx.pop(i, None)
                gs.transactions.pop(i, None)
                del self.queues[i]

    def back(self, i: int, rec: dict[str, Any]):
        """Vehicle ``i`` was silent and is back: does it still hold its mission?  Re-upload only if not."""
        lk = self.links[i]
        st = self.states[i]
        d = gcs.Download(link=lk)
        yield d
        want = self.flying_mission(i)
        if d.error:
            rec["holds_mission"] = None
            self.events.event(
                LOG_WARN, f"uav{i}: back, but its mission could not be read ({d.error})", kind="back"
            )
            return
        if st.dialect.first_difference(want, d.items) is None:
            rec["holds_mission"] = True
            self.events.event(
                LOG_INFO,
                f"uav{i}: back, holds its mission ({len(want)} items, at item {st.current}): not re-uploaded",
            )
            return
        rec["holds_mission"] = False
        self.missions_lost += 1
        self.events.event(
            LOG_WARN, f"uav{i}: back without its mission ({len(d.items)} items held): re-uploading"
        )
        yield from self.upload(i, want, start_at=st.current)

    def flying_mission(self, i: int) -> list[MissionItem]:
        """The mission vehicle ``i`` should hold now (re-planned: the tail it was sent); none before
        the day's missions are made."""
        if self.summary is None:
            return []
        off = self.summary.seq_offset[i]
        tail = self.summary.missions[i][off:]
        first = next((k for k, it in enumerate(tail) if it.kind != HOME), 0)
        return [dataclasses.replace(it, seq=k, current=int(k == first)) for k, it in enumerate(tail)]

    def upload(self, i: int, items: list[MissionItem], start_at: int = 0, on_done=None):
        """Upload ``items`` and fly them from ``start_at``: whole uploads begun again after a backoff, at
        least the run's ``upload_attempts`` times and then until its deadline (``upload_deadline_s``,
        default :func:`gcs.mission_deadline_s`); ``on_done`` is called once, as soon as the vehicle may
        fly the new mission (its last item sent: the messages after it are about the new mission)."""
        lk = self.links[i]
        once = _Once(on_done)
        link = self.cfg
        t0, tries = time.monotonic(), 0
        limit = link.upload_deadline_s or gcs.mission_deadline_s(lk, len(items))
        while True:
            up = gcs.Upload(link=lk, items=items, on_last_sent=once)
            yield up
            if up.error is None and up.unsure:  # its end was not heard for sure: the read-back decides
                d = gcs.Download(link=lk)
                yield d
                up.error = d.error or self.states[i].dialect.first_difference(items, d.items)
            tries += 1
            if up.error is None:
                break
            wait = gcs.restart_wait_s(up.error, tries, max(1, link.upload_attempts), t0, limit)
            if wait is None:
                break
            yield gcs.Pause(link=lk, timeout_s=wait)
            lk.restarted(up.error)
        if up.error is not None:
            self.missions_lost += 1
            self.events.event(LOG_ERROR, f"uav{i}: mission upload failed: {up.error}", kind="upload")
            return
        self.uploads += 1
        once()  # an empty mission has no last item
        first = max(start_at, next((it.seq for it in items if it.kind != HOME), 0))
        if items:
            st = self.states[i]
            err = yield from restart_job(lk, st.dialect, items, first, st.in_mission)
            if err:
                self.events.event(LOG_WARN, f"uav{i}: starting the new mission: {err}", kind="upload")
        self.events.event(
            LOG_INFO, f"uav{i}: new mission uploaded ({len(items)} items) and started at item {first}"
        )


class _Once:
    """Call ``fn`` (if any) the first time this is called."""

    def __init__(self, fn: Any):
        self.fn = fn

    def __call__(self) -> None:
        fn, self.fn = self.fn, None
        if fn is not None:
            fn()
