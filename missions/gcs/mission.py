"""The mission protocol, ground-station side (mavlink.io "Mission Protocol"): upload MISSION_COUNT ->
MISSION_REQUEST_INT (seq) -> MISSION_ITEM_INT ... -> MISSION_ACK; download MISSION_REQUEST_LIST ->
MISSION_COUNT -> MISSION_REQUEST_INT (seq) -> MISSION_ITEM_INT ... -> MISSION_ACK."""

from __future__ import annotations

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


@dataclass
class Upload(Transaction):
    """Upload ``items``; ``on_last_sent`` is called when the last item is first sent: a vehicle may fly
    the new mission from the moment it has it, before its MISSION_ACK arrives (PX4, the twin)."""

    items: list[MissionItem] = field(default_factory=list)
    on_last_sent: Callable[[], None] | None = None
    _last_sent: int = -1
    requested: int = 0
    _sent_seqs: set[int] = field(default_factory=set)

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
            self.link.send(item_msg(self.link, self.items[self._last_sent]))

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
            self.link.send(item_msg(self.link, self.items[seq]))
            self._last_sent = seq
            if seq == len(self.items) - 1 and self.on_last_sent is not None:
                self.on_last_sent()
                self.on_last_sent = None
            self.requested += 1
            self._tries = 0
            self._arm()
        elif t == "MISSION_ACK" and getattr(msg, "mission_type", 0) == 0:
            if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                if self._last_sent == len(self.items) - 1 or not self.items:
                    self.done = True
                # an ACCEPTED before the last item is a stale ack of an earlier transfer: ignore
            else:
                name = mavlink.enums["MAV_MISSION_RESULT"].get(msg.type)
                self.fail(f"mission rejected: {name.name if name else msg.type}")

    def retry_stage(self) -> str:
        return "mission upload: " + ("MISSION_COUNT" if self._last_sent < 0 else f"item {self._last_sent}")

    def timeout_reason(self) -> str:
        stage = "MISSION_COUNT" if self._last_sent < 0 else f"item {self._last_sent}"
        return f"mission upload timed out after {stage} ({self.retries} retries of {self.timeout_s:g} s)"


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
            self._tries = 0
            if self.count == 0:
                self._finish()
            else:
                self._request(0)
                self._arm()
        elif t == "MISSION_ITEM_INT" and self.count >= 0 and msg.seq == len(self.items):
            self.items.append(item_from_msg(msg))
            self._tries = 0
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
        return f"mission download timed out at {stage} ({self.retries} retries of {self.timeout_s:g} s)"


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


def upload_and_verify(
    gs: GroundStation,
    missions: list[list[MissionItem]],
    attempts: int = 1,
    compare: list[Compare] | None = None,
) -> list[str | None]:
    """Upload each link's mission concurrently, download it back and compare; per link an error or None.

    ``compare`` (per link; default bit for bit) says whether a read-back means what was sent: each
    autopilot reads some fields back its own way (its dialect's ``first_difference``).  ``attempts`` > 1:
    a link whose upload or read-back failed (e.g. its 5 protocol retries ran out on a lossy link) is
    uploaded again from MISSION_COUNT, up to ``attempts`` times in all; each repeat counts as a retry of
    the link."""
    cmp = compare or [key_compare] * len(gs.links)
    errors: list[str | None] = [None] * len(gs.links)
    todo = list(range(len(gs.links)))
    for attempt in range(max(1, attempts)):
        if attempt:
            for k in todo:
                gs.links[k].retried(f"mission upload repeated from the start ({errors[k]})")
        errs = _upload_and_verify_once(
            gs, [gs.links[k] for k in todo], [missions[k] for k in todo], [cmp[k] for k in todo]
        )
        for k, e in zip(todo, errs, strict=True):
            errors[k] = e
        todo = [k for k in todo if errors[k] is not None]
        if not todo:
            break
    return errors


def _upload_and_verify_once(
    gs: GroundStation, links: list[Link], missions: list[list[MissionItem]], compare: list[Compare]
) -> list[str | None]:
    ups = [Upload(link=lk, items=m) for lk, m in zip(links, missions, strict=True)]
    gs.run_all(ups)
    errors: list[str | None] = [u.error for u in ups]
    pos = {lk.index: k for k, lk in enumerate(links)}
    downs = [Download(link=lk) for lk, e in zip(links, errors, strict=True) if e is None]
    gs.run_all(downs)
    for d in downs:
        k = pos[d.link.index]
        errors[k] = d.error or compare[k](missions[k], d.items)
    return errors
