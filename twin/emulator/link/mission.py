"""The MAVLink mission protocol of one vehicle: mission types MISSION, FENCE and RALLY.

* Upload: MISSION_COUNT, then the vehicle asks for each item in turn (MISSION_REQUEST_INT, or
  MISSION_REQUEST once a legacy MISSION_ITEM came or where the personality always does) and applies
  the mission only when the last item is accepted, never half of one.  For an item other than the
  one asked for, the one asked for is asked for again (after the personality's MISSION_ACK, if it
  sends one); a repeat of the item before it is the answer to a request asked twice, and the timer
  asks again if need be.  The timers
  run on the vehicle's clock (simulated seconds): a missing item is asked for again every
  ``upload_retry_s``; an upload without a wanted item for ``upload_timeout_s`` is given up, with the
  personality's STATUSTEXT and MISSION_ACK.  A paused clock, or one driven as fast as it can go
  ("max"), keeps no pace a ground station could follow: there the timers count wall seconds; a
  give-up never comes sooner than :data:`TIMEOUT_MIN_WALL_S` wall seconds (a ground station's round
  trip on a busy host at a high speed-up).  One partner uploads at a time; an upload whose partner
  has been silent for :data:`MISSION_RETRY_S` gives way to a new one.
* Fence and rally items (MAV_CMD_NAV_FENCE_*, MAV_CMD_NAV_RALLY_POINT) are stored and read back as
  the autopilot does; the twin flies no fence and returns to its home, not to a rally point.
* Download: MISSION_REQUEST_LIST, MISSION_REQUEST_INT / MISSION_REQUEST.
* MISSION_CLEAR_ALL, MISSION_SET_CURRENT, MISSION_ACK (the end of a download, or a cancel).

Items arrive in a global frame (relative, terrain or AMSL altitude) and are converted to
:class:`~twin.emulator.vehicle.MissionItem` with their local ENU target; what the vehicle cannot fly is
refused with the MISSION_ACK the mission spec names.  The personality (:mod:`twin.emulator.personality`)
adds its own: which frames a NAV_DELAY may have, whether seq 0 is the home, and how items read back
(frames, NaN parameters, the ``current`` flag).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from uav_twin.twin.emulator.clock import SimClock
from uav_twin.twin.emulator.link.mission_items import INT_FRAME, ItemDecoder
from uav_twin.twin.emulator.link.telemetry import Telemetry
from uav_twin.twin.emulator.personality import Personality
from uav_twin.twin.emulator.vehicle import (
    ACCEPTED,
    SEV_WARNING,
    MissionItem,
    Vehicle,
)
from uav_twin.twin.model.geo import LocalFrame

M = mavlink
MAX_MISSION_ITEMS = 1000
#: vehicle-clock s of silence after which another partner's MISSION_COUNT takes over an upload
MISSION_RETRY_S = 1.5
#: wall s an upload is kept at least before it is given up (see the module docstring)
TIMEOUT_MIN_WALL_S = 1.0
FENCE, RALLY = M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
Stamp = tuple[float, float]  # (vehicle-clock s, wall s) of an event
_FLOAT_FRAME = {v: k for k, v in INT_FRAME.items()}


class _Upload:
    """One upload in progress: its partner (sysid, compid), the items so far, when (:data:`Stamp`) the
    vehicle last asked and the partner last moved the upload on."""

    __slots__ = ("count", "expected", "int_mode", "items", "last_rx", "last_tx", "mission_type", "partner")

    def __init__(
        self, partner: tuple[int, int], count: int, mission_type: int, now: Stamp, int_mode: bool = True
    ):
        self.partner = partner
        self.count = count
        self.mission_type = mission_type
        self.items: list[MissionItem] = []
        self.expected = 0
        self.int_mode = int_mode
        self.last_tx = now
        self.last_rx = now


class MissionProtocol:
    """Upload, download, clear and set-current for one vehicle; answers go to the telemetry queue."""

    def __init__(self, vehicle: Vehicle, telemetry: Telemetry, frame: LocalFrame, clock: SimClock):
        self.v = vehicle
        self.telemetry = telemetry
        self.geo = frame
        self.clock = clock
        self.decode = ItemDecoder(vehicle, telemetry, frame)
        self.upload: _Upload | None = None
        self.stored: dict[int, list[MissionItem]] = {FENCE: [], RALLY: []}
        self.home_listed = vehicle.p.home_slot  # an empty mission reads back its home (until a clear)
        self._last_upload_done: tuple[tuple[int, int], int] | None = None  # (partner, count)
        self.refused = 0  # MISSION_ACKs sent with an error (upload refused or cancelled)

    def handlers(self) -> dict[str, Callable[[Any, tuple[int, int]], None]]:
        """The messages this protocol answers: MAVLink type name -> handler(msg, partner)."""
        return {
            "MISSION_COUNT": self.on_count,
            "MISSION_ITEM_INT": self.on_item_int,
            "MISSION_ITEM": self.on_item,
            "MISSION_REQUEST_LIST": self.on_request_list,
            "MISSION_REQUEST_INT": self.on_request_int,
            "MISSION_REQUEST": self.on_request,
            "MISSION_ACK": self.on_ack,
            "MISSION_CLEAR_ALL": self.on_clear_all,
            "MISSION_SET_CURRENT": self.on_set_current,
        }

    def _ack(self, partner: tuple[int, int], result: int, mission_type: int = 0) -> None:
        """Queue MISSION_ACK ``result`` (a MAV_MISSION_RESULT) to ``partner``; errors are counted."""
        if result != M.MAV_MISSION_ACCEPTED:
            self.refused += 1
        self.telemetry.reply("mission_ack", partner[0], partner[1], result, mission_type)

    def _request_item(self, up: _Upload) -> None:
        """Ask the uploading partner for the item it owes next."""
        name = "mission_request_int" if up.int_mode else "mission_request"
        self.telemetry.reply(name, up.partner[0], up.partner[1], up.expected, up.mission_type)
        up.last_tx = self._now()

    def _now(self, wall: float | None = None) -> Stamp:
        return self.clock.now(), time.monotonic() if wall is None else wall

    def _elapsed(self, since: Stamp, now: Stamp) -> float:
        """Seconds from ``since`` to ``now`` on the vehicle's clock (wall seconds where the clock is
        paused or runs as fast as it can: see the module docstring)."""
        if self.clock.paused or self.clock.is_max:
            return now[1] - since[1]
        return now[0] - since[0]

    # ------------------------------------------------------------------ upload
    def on_count(self, msg: Any, partner: tuple[int, int]) -> None:
        """MISSION_COUNT: start an upload (0 items: clear the mission)."""
        mt = getattr(msg, "mission_type", 0)
        if mt not in (M.MAV_MISSION_TYPE_MISSION, FENCE, RALLY):
            self._ack(partner, M.MAV_MISSION_UNSUPPORTED, mt)
            return
        up = self.upload
        if up is not None and up.partner != partner:
            if self._elapsed(up.last_rx, self._now()) < MISSION_RETRY_S:
                self._ack(partner, M.MAV_MISSION_DENIED, mt)
                return
            # an upload its partner abandoned does not lock the vehicle: cancel it, take the new one
            self._ack(up.partner, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            self.upload = None
        if msg.count > MAX_MISSION_ITEMS:
            self.upload = None
            self._ack(partner, M.MAV_MISSION_NO_SPACE, mt)
            return
        if msg.count == 0:
            self.upload = None
            self._store(mt, [])
            self._ack(partner, M.MAV_MISSION_ACCEPTED, mt)
            return
        self.upload = _Upload(partner, msg.count, mt, self._now(), self.v.p.request_int)
        self._request_item(self.upload)

    def on_item_int(self, msg: Any, partner: tuple[int, int]) -> None:
        self._on_item(msg, partner, is_int=True)

    def on_item(self, msg: Any, partner: tuple[int, int]) -> None:
        self._on_item(msg, partner, is_int=False)

    def _on_item(self, msg: Any, partner: tuple[int, int], is_int: bool) -> None:
        """One uploaded item: the next one is requested, and the last one applies the mission."""
        mt = getattr(msg, "mission_type", 0)
        up = self.upload
        if up is None or up.partner != partner:
            done = self._last_upload_done
            if done is not None and done[0] == partner and msg.seq == done[1] - 1:
                self._ack(partner, self.v.p.late_last_item_ack, mt)  # perhaps our ACK was lost
            else:
                self._ack(partner, M.MAV_MISSION_ERROR, mt)
            return
        if mt != up.mission_type:
            self.upload = None
            self._ack(partner, M.MAV_MISSION_ERROR, mt)
            return
        if not is_int:
            up.int_mode = False
        if msg.seq != up.expected:  # out of order: ask again for the one we need
            if self.v.p.out_of_sequence_ack is not None:
                self._ack(partner, self.v.p.out_of_sequence_ack, mt)
            if msg.seq != up.expected - 1:  # a repeat of the last one answers a request asked twice
                self._request_item(up)
            return
        try:
            convert = self.decode.item if mt == M.MAV_MISSION_TYPE_MISSION else self.decode.geo_item
            item, err = convert(msg, is_int)
        except (ValueError, OverflowError):  # a non-finite value where a number is needed
            item, err = None, M.MAV_MISSION_INVALID
        if err != M.MAV_MISSION_ACCEPTED:
            self.upload = None
            self._ack(partner, err, mt)
            return
        up.items.append(item)  # type: ignore[arg-type]
        up.expected += 1
        up.last_rx = self._now()
        if up.expected < up.count:
            self._request_item(up)
            return
        self.upload = None
        self._last_upload_done = (partner, up.count)
        self._store(mt, up.items)
        self._ack(partner, M.MAV_MISSION_ACCEPTED, mt)

    def _store(self, mission_type: int, items: list[MissionItem]) -> None:
        """The items of a finished upload (none: cleared) become the vehicle's ``mission_type``."""
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            self.home_listed = self.home_listed and bool(items)
            self.v.set_mission(items)
        else:
            self.stored[mission_type] = list(items)

    def tick(self, wall_now: float) -> bool:
        """Ask again for a missing item, or give the upload up (the personality's timers on the
        vehicle's clock, see the module docstring); True if something was queued."""
        up = self.upload
        if up is None:
            return False
        p = self.v.p
        now = self._now(wall_now)
        late = self._elapsed(up.last_rx, now) >= p.upload_timeout_s
        if late and now[1] - up.last_rx[1] >= TIMEOUT_MIN_WALL_S:
            self.upload = None
            self.telemetry.say(*p.upload_timeout_text)
            if p.upload_timeout_ack is not None:
                self._ack(up.partner, p.upload_timeout_ack, up.mission_type)
            return True
        if late or self._elapsed(up.last_tx, now) < p.upload_retry_s:
            return False
        self._request_item(up)
        return True

    # ------------------------------------------------------------------ item conversion
    def _items(self, mission_type: int) -> list[MissionItem]:
        """The stored items of ``mission_type`` (ArduPilot's empty mission holds its home until a
        clear)."""
        if mission_type != M.MAV_MISSION_TYPE_MISSION:
            return self.stored.get(mission_type, [])
        if not self.v.mission and self.home_listed:
            return [self.decode.home(None)]
        return self.v.mission

    # ------------------------------------------------------------------ download and the rest
    def on_request_list(self, msg: Any, partner: tuple[int, int]) -> None:
        """MISSION_REQUEST_LIST: MISSION_COUNT of the mission type asked for."""
        mt = getattr(msg, "mission_type", 0)
        self.telemetry.reply("mission_count", partner[0], partner[1], len(self._items(mt)), mt)

    def on_request_int(self, msg: Any, partner: tuple[int, int]) -> None:
        self._send_item(msg, partner, True)

    def on_request(self, msg: Any, partner: tuple[int, int]) -> None:
        self._send_item(msg, partner, False)

    def _send_item(self, msg: Any, partner: tuple[int, int], as_int: bool) -> None:
        """Item ``msg.seq`` as MISSION_ITEM_INT (degE7) or MISSION_ITEM (float degrees), in the
        personality's read-back form (:func:`readback`)."""
        mt = getattr(msg, "mission_type", 0)
        items = self._items(mt)
        if not 0 <= msg.seq < len(items):
            self._ack(partner, M.MAV_MISSION_INVALID_SEQUENCE, mt)
            return
        it = items[msg.seq]
        p = self.v.p
        cur = 1 if p.readback_marks_current and it.seq == self.v.current else 0
        frame, params = readback(p, it)
        reply = self.telemetry.reply
        if as_int:
            reply(
                "mission_item_int",
                partner[0], partner[1], it.seq, frame, it.command, cur, it.autocontinue,
                *params, it.x, it.y, it.z, mt,
            )  # fmt: skip
        else:
            reply(
                "mission_item",
                partner[0], partner[1], it.seq, _FLOAT_FRAME.get(frame, frame), it.command, cur,
                it.autocontinue, *params, it.x / 1e7, it.y / 1e7, it.z, mt,
            )  # fmt: skip

    def on_ack(self, msg: Any, partner: tuple[int, int]) -> None:
        """The end of a download (nothing to keep), or the partner cancelling its upload."""
        if self.upload is not None and self.upload.partner == partner:
            self.upload = None

    def on_clear_all(self, msg: Any, partner: tuple[int, int]) -> None:
        """MISSION_CLEAR_ALL: clears the mission type asked for (ALL: every one) and any upload."""
        mt = getattr(msg, "mission_type", 0)
        every = mt == M.MAV_MISSION_TYPE_ALL
        for kind in (M.MAV_MISSION_TYPE_MISSION, FENCE, RALLY):
            if every or mt == kind:
                self.upload = None
                self._store(kind, [])
        self._ack(partner, M.MAV_MISSION_ACCEPTED, mt)

    def on_set_current(self, msg: Any, partner: tuple[int, int]) -> None:
        """MISSION_SET_CURRENT: jump to item ``msg.seq``; answered with MISSION_CURRENT."""
        tm = self.telemetry
        if self.v.set_current(msg.seq) != ACCEPTED and self.v.p.set_current_error:
            tm.say(SEV_WARNING, self.v.p.set_current_error)
        tm.flush_events()
        tm.queue.append(tm.build("mission_current"))


def readback(p: Personality, it: MissionItem) -> tuple[int, tuple[float, float, float, float]]:
    """(frame, param1..param4) of a stored item as personality ``p`` reads it back."""
    frame = p.readback_command_frames.get(it.command, p.readback_frames.get(it.frame, it.frame))
    params = [it.param1, it.param2, it.param3, it.param4]
    for cmd, k, only_nan, value in p.readback_rules:
        if cmd == it.command and (not only_nan or math.isnan(params[k - 1])):
            params[k - 1] = value
    if p.readback_nan is not None:
        params = [p.readback_nan if math.isnan(x) else x for x in params]
    return frame, (params[0], params[1], params[2], params[3])
