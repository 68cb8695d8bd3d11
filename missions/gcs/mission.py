"""The mission protocol, ground-station side (mavlink.io "Mission Protocol"): upload MISSION_COUNT ->
MISSION_REQUEST_INT (seq) -> MISSION_ITEM_INT ... -> MISSION_ACK; download MISSION_REQUEST_LIST ->
MISSION_COUNT -> MISSION_REQUEST_INT (seq) -> MISSION_ITEM_INT ... -> MISSION_ACK."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uav_twin.missions.gcs.link import Link
from uav_twin.missions.gcs.station import GroundStation
from uav_twin.missions.gcs.transaction import Transaction
from uav_twin.missions.items import MissionItem


def item_msg(link: Link, it: MissionItem) -> Any:
    return mavlink.MAVLink_mission_item_int_message(
        link.sysid,
        link.compid,
        it.seq,
        it.frame,
        it.command,
        it.current,
        it.autocontinue,
        it.param1,
        it.param2,
        it.param3,
        it.param4,
        it.x,
        it.y,
        it.z,
        it.mission_type,
    )


def item_from_msg(m: Any) -> MissionItem:
    return MissionItem(
        seq=m.seq,
        command=m.command,
        param1=m.param1,
        param2=m.param2,
        param3=m.param3,
        param4=m.param4,
        x=m.x,
        y=m.y,
        z=m.z,
        frame=m.frame,
        current=m.current,
        autocontinue=m.autocontinue,
        mission_type=getattr(m, "mission_type", 0),
    )


#: how an upload's error begins when the vehicle refused the mission (it is not asked again)
REJECTED = "mission rejected"


@dataclass
class Upload(Transaction):
    """Upload ``items``; ``on_last_sent`` is called when the last item is first sent: a vehicle may fly
    the new mission from the moment it has it, before its MISSION_ACK arrives (PX4, the twin).

    MAV_MISSION_OPERATION_CANCELLED is the vehicle giving the transfer up (ArduCopter: 8 s of its
    clock without the item it asked for, 0.2 wall s at a 40x speed-up), not a refusal of the mission:
    the upload fails and is begun again like one whose retries ran out.
    A refusal that answers a second copy of the last item is not taken as the vehicle's word: the
    first copy may have completed the upload and its ACCEPTED been lost, and ArduCopter answers an
    item that arrives after an upload with MAV_MISSION_ERROR.  Such an upload ends ``unsure`` and
    the read-back that follows it decides."""

    items: list[MissionItem] = field(default_factory=list)
    on_last_sent: Callable[[], None] | None = None
    _last_sent: int = -1
    requested: int = 0
    _sent_seqs: set[int] = field(default_factory=set)
    _last_copies: int = 0  # copies of the last item sent
    unsure: bool = False

    def start(self) -> None:
        self._send_count()
        self._arm()

    def _send_count(self) -> None:
        self.link.send(
            mavlink.MAVLink_mission_count_message(self.link.sysid, self.link.compid, len(self.items), 0)
        )

    def resend(self) -> None:
        if self._last_sent < 0:
            self._send_count()
        else:
            self._send_item(self._last_sent)

    def _send_item(self, seq: int) -> None:
        self.link.send(item_msg(self.link, self.items[seq]))
        self._last_sent = seq
        self._last_copies += seq == len(self.items) - 1

    def on_message(self, msg: Any) -> None:
        t = msg.get_type()
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if getattr(msg, "mission_type", 0) != 0:
                return
            seq = msg.seq
            if not 0 <= seq < len(self.items):
                self.fail(f"vehicle requested item {seq} of a {len(self.items)}-item mission")
                return
            if seq in self._sent_seqs:  # the vehicle asks again: its request or our item was lost
                self.link.retried(f"mission upload: item {seq} re-requested by the vehicle")
            self._sent_seqs.add(seq)
            self._send_item(seq)
            if seq == len(self.items) - 1 and self.on_last_sent is not None:
                self.on_last_sent()
                self.on_last_sent = None
            self.requested += 1
            self._answered()
        elif t == "MISSION_ACK" and getattr(msg, "mission_type", 0) == 0:
            if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                if self._last_sent == len(self.items) - 1 or not self.items:
                    self._answered(rearm=False)
                    self.done = True
                # an ACCEPTED before the last item is a stale ack of an earlier transfer: ignore
            else:
                e = mavlink.enums["MAV_MISSION_RESULT"].get(msg.type)
                name = e.name if e else str(msg.type)
                if self._last_copies > 1:  # it may answer a copy sent after the upload ended
                    self.link.retried(f"mission upload: {name} after the last item was sent again")
                    self._answered(rearm=False)
                    self.unsure = self.done = True
                elif msg.type == mavlink.MAV_MISSION_OPERATION_CANCELLED:  # it gave up waiting
                    self.fail(f"the vehicle cancelled the upload ({name}): items came too late")
                else:
                    self.fail(f"{REJECTED}: {name}")

    def retry_stage(self) -> str:
        return "mission upload: " + ("MISSION_COUNT" if self._last_sent < 0 else f"item {self._last_sent}")

    def timeout_reason(self) -> str:
        stage = "MISSION_COUNT" if self._last_sent < 0 else f"item {self._last_sent}"
        return f"mission upload timed out after {stage} ({self.retries_text()})"


@dataclass
class Download(Transaction):
    count: int = -1
    items: list[MissionItem] = field(default_factory=list)

    def start(self) -> None:
        self.resend()
        self._arm()

    def _request(self, seq: int) -> None:
        self.link.send(mavlink.MAVLink_mission_request_int_message(self.link.sysid, self.link.compid, seq, 0))

    def resend(self) -> None:
        if self.count < 0:
            self.link.send(mavlink.MAVLink_mission_request_list_message(self.link.sysid, self.link.compid, 0))
        elif len(self.items) < self.count:
            self._request(len(self.items))

    def on_message(self, msg: Any) -> None:
        t = msg.get_type()
        if getattr(msg, "mission_type", 0) != 0:
            return
        if t == "MISSION_COUNT" and self.count < 0:
            self.count = msg.count
            self._answered(rearm=False)
            if self.count == 0:
                self._finish()
            else:
                self._request(0)
                self._arm()
        elif t == "MISSION_ITEM_INT" and self.count >= 0 and msg.seq == len(self.items):
            self.items.append(item_from_msg(msg))
            self._answered(rearm=False)
            if len(self.items) == self.count:
                self._finish()
            else:
                self._request(len(self.items))
                self._arm()

    def _finish(self) -> None:
        self.link.send(
            mavlink.MAVLink_mission_ack_message(
                self.link.sysid, self.link.compid, mavlink.MAV_MISSION_ACCEPTED, 0
            )
        )
        self.done = True

    def retry_stage(self) -> str:
        return "mission download: " + (
            "MISSION_REQUEST_LIST" if self.count < 0 else f"item {len(self.items)}"
        )

    def timeout_reason(self) -> str:
        stage = "MISSION_REQUEST_LIST" if self.count < 0 else f"item {len(self.items)}"
        return f"mission download timed out at {stage} ({self.retries_text()})"


Compare = Callable[[list[MissionItem], list[MissionItem]], "str | None"]


def key_compare(sent: list[MissionItem], got: list[MissionItem]) -> str | None:
    """Bit for bit (the twin's read-back); None when equal, else the first difference."""
    want = [it.key() for it in sent]
    have = [it.key() for it in got]
    if want == have:
        return None
    bad = next(
        (j for j, (a, b) in enumerate(zip(want, have, strict=False)) if a != b), min(len(want), len(have))
    )
    return f"mission read back differs from the upload at item {bad} ({len(have)} of {len(want)} items)"


#: the least a vehicle's upload-and-verify may take with its restarts, wall s
MIN_MISSION_DEADLINE_S = 30.0


def mission_deadline_s(link: Link, n_items: int) -> float:
    """Wall seconds an upload and read-back of ``n_items`` may take on ``link``, whole restarts
    included: 4x the expected time of its 2 (n + 2) steps at the link's measured loss and round trip
    (a lost step costs a step timeout), plus the restarts' backoff; at least
    :data:`MIN_MISSION_DEADLINE_S`."""
    q = link.step_loss()
    rtt = link.srtt if link.srtt is not None else link.step_timeout() / 4.0
    per_step = rtt + q / (1.0 - q) * link.step_timeout()
    return max(MIN_MISSION_DEADLINE_S, 4.0 * 2 * (n_items + 2) * per_step + 15.0)


def restart_backoff_s(restart: int) -> float:
    """The pause before whole restart number ``restart`` (1, 2, ...): 0.25 s doubling, at most 8 s."""
    return min(8.0, 0.25 * 2.0 ** (restart - 1))


def restart_wait_s(error: str, tries: int, attempts: int, t0: float, limit_s: float) -> float | None:
    """After whole try number ``tries`` failed with ``error``: the backoff before the next, or None
    when there is none (the vehicle refused the mission, or ``attempts`` tries are made and the next
    would start past ``limit_s`` wall s from ``t0``)."""
    if error.startswith(REJECTED):
        return None
    wait = restart_backoff_s(tries)
    if tries >= attempts and time.monotonic() + wait >= t0 + limit_s:
        return None
    return wait


def upload_and_verify(
    gs: GroundStation,
    missions: list[list[MissionItem]],
    attempts: int = 1,
    compare: list[Compare] | None = None,
    deadline_s: float | None = None,
) -> list[str | None]:
    """Upload each link's mission concurrently, download it back and compare; per link an error or None.

    ``compare`` (per link; default bit for bit) says whether a read-back means what was sent: each
    autopilot reads some fields back its own way (its dialect's ``first_difference``).  A link whose
    upload or read-back failed (e.g. a step's retries ran out on a lossy link) is uploaded again from
    MISSION_COUNT after a backoff (:func:`restart_wait_s`), at least ``attempts`` times in all and
    then for as long as its deadline allows (``deadline_s`` wall s from now, default
    :func:`mission_deadline_s` of its mission on its link as measured so far); each restart counts as
    a retry and a restart of the link.  A vehicle that refuses the mission is not asked again."""
    cmp = compare or [key_compare] * len(gs.links)
    t0 = time.monotonic()
    errors: list[str | None] = [None] * len(gs.links)
    todo, tries = list(range(len(gs.links))), 0
    while todo:
        errs = _upload_and_verify_once(
            gs, [gs.links[k] for k in todo], [missions[k] for k in todo], [cmp[k] for k in todo]
        )
        tries += 1
        waits: dict[int, float] = {}
        for k, e in zip(todo, errs, strict=True):
            errors[k] = e
            if e is None:
                continue
            limit = (
                deadline_s if deadline_s is not None else mission_deadline_s(gs.links[k], len(missions[k]))
            )
            wait = restart_wait_s(e, tries, max(1, attempts), t0, limit)
            if wait is not None:
                waits[k] = wait
        todo = list(waits)
        if todo:
            _pause(gs, max(waits.values()))
            for k in todo:
                gs.links[k].restarted(errors[k] or "")
    return errors


def _pause(gs: GroundStation, wall_s: float) -> None:
    """Wait ``wall_s``, still reading the links (heartbeats go on)."""
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        gs.poll(min(0.05, max(0.0, end - time.monotonic())))


def _upload_and_verify_once(
    gs: GroundStation, links: list[Link], missions: list[list[MissionItem]], compare: list[Compare]
) -> list[str | None]:
    ups = [Upload(link=lk, items=m) for lk, m in zip(links, missions, strict=True)]
    gs.run_all(
        ups, deadline_s=max(mission_deadline_s(lk, len(m)) for lk, m in zip(links, missions, strict=True))
    )
    errors: list[str | None] = [u.error for u in ups]
    pos = {lk.index: k for k, lk in enumerate(links)}
    downs = [Download(link=lk) for lk, e in zip(links, errors, strict=True) if e is None]
    gs.run_all(
        downs,
        deadline_s=max(
            [mission_deadline_s(d.link, len(missions[pos[d.link.index]])) for d in downs] or [0.0]
        ),
    )
    for d in downs:
        k = pos[d.link.index]
        errors[k] = d.error or compare[k](missions[k], d.items)
    return errors
