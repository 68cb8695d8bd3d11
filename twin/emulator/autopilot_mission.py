"""The mission executor of one emulated UAV: the mission it holds, starting it, its current item, and
flying each item (take-off, waypoints and loiters, delays, landings, speed changes) as the vehicle's
personality (:mod:`twin.emulator.personality`: PX4 or ArduPilot) says.

:class:`MissionExecutor` is the part of :class:`twin.emulator.vehicle.Vehicle` that runs missions; the
commands and arming it relies on are :class:`twin.emulator.autopilot.Autopilot`'s, and the vehicle's
motion (the queue of operations, :class:`Op`) carries each item out at the vehicle's simulated time.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

from uav_twin.twin.emulator.mission import (
    ACCEPTED,
    DENIED,
    DO_CHANGE_SPEED,
    FAILED,
    MS_ACTIVE,
    MS_COMPLETE,
    MS_NO_MISSION,
    MS_NOT_STARTED,
    MS_PAUSED,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    POSITION_COMMANDS,
    SEV_CRITICAL,
    SEV_INFO,
    MissionItem,
    Op,
    delay_field,
    utc_wait_s,
)
from uav_twin.twin.emulator.params import ParamTable
from uav_twin.twin.emulator.personality import Personality
from uav_twin.twin.model.scenario import Scenario
from uav_twin.twin.model.solar import site_midnight_unix


class MissionExecutor:
    """The mission executor of :class:`twin.emulator.vehicle.Vehicle` (a mixin: the vehicle owns the
    state named below; :meth:`_init_mission` sets up the mission's own)."""

    p: Personality
    s: Scenario
    params: ParamTable
    t: float
    alt: float
    armed: bool
    mode: str
    home: tuple[float, float]
    v_dn: float
    v_takeoff: float
    takeoff_alt: float
    outbox: list[tuple]
    _ops: deque[Op]
    _ground_gen: int
    on_ground: bool
    _say: Callable[[int, str], None]
    _try_arm: Callable[[], bool]
    _disarm: Callable[[str], None]
    _disarm_after: Callable[[float, str], None]
    _replace_ops: Callable[[], None]
    hold: Callable[..., int]
    change_speed: Callable[[int, float], int]
    _queue_land: Callable[..., None]
    _queue_goto: Callable[..., None]

    def _init_mission(self) -> None:
        """No mission yet."""
        self.mission: list[MissionItem] = []
        self.current = self.p.first_item
        self.current_unset = False  # uploaded, not yet run or set (MISSION_CURRENT per personality)
        self.mission_state = MS_NO_MISSION
        self.mission_valid = True
        self.mission_id = 0
        self._blocked: int | None = None  # an item that waits for the vehicle to be armed
        self._last_reached: tuple[float, tuple] | None = None  # (t, outbox entry) of the last reached

    # ------------------------------------------------------------------ the mission and its start
    def set_mission(self, items: list[MissionItem]) -> None:
        """Replace the mission (after a complete upload).  The current item is the one flagged
        current, else the previous one while in range; in the mission mode that item restarts."""
        p = self.p
        self.mission = list(items)
        self.mission_id = (self.mission_id + 1) & 0xFFFFFFFF
        n = len(self.mission)
        flagged = [it.seq for it in self.mission if it.current]
        cur = flagged[0] if flagged else min(self.current, n - 1)
        self.current = max(cur, min(p.first_item, n - 1), 0)
        self.current_unset = not flagged
        takeoffs = [it for it in self.mission if it.command == NAV_TAKEOFF]
        two = len(takeoffs) > 1 or any(t.rel_alt <= 0 for t in takeoffs)
        self.mission_valid = not (p.single_takeoff and two)
        running = self.mode == p.mission_mode and self.mission_state in (MS_ACTIVE, MS_COMPLETE)
        if not self.mission or not self.mission_valid:
            self.mission_state = MS_NO_MISSION
            if self.mode == p.mission_mode:
                self.hold()
        elif running:
            self.mission_state = MS_ACTIVE
            self._replace_ops()
            self._begin_item(self.current)
        else:
            self.mission_state = MS_NOT_STARTED
        self.outbox.append(("current",))

    def clear_mission(self) -> None:
        self.set_mission([])

    def mission_start(self, first: float, last: float) -> int:
        """MAV_CMD_MISSION_START(first, last) as the personality answers it."""
        if self.p.start_params_denied:  # ArduPilot: from the current item; after the end, from the first
            if first != 0.0 or last != 0.0:
                return DENIED
            return self.start_mission(self.p.first_item if self.mission_state == MS_COMPLETE else None)
        return self.start_mission(int(first) if math.isfinite(first) and first > 0 else 0)

    def start_mission(self, first: int | None, arm: bool | None = None) -> int:
        """Run the mission from ``first`` (None: the current item); ``arm`` (default: whether the
        personality's MISSION_START arms) arms the vehicle first."""
        p = self.p
        if not self.mission or not self.mission_valid:
            self._say(SEV_CRITICAL, p.invalid_text or "Mission start denied: no mission")
            return DENIED
        if first is not None:
            if not 0 <= first < len(self.mission):
                return DENIED
            self.current = max(first, p.first_item) if len(self.mission) > p.first_item else first
        grounded = self.armed and self.on_ground
        if p.start_needs_takeoff and grounded and not self._next_is_takeoff(self.current):
            self._say(SEV_CRITICAL, "Auto: Missing Takeoff Cmd")
            self._say(SEV_CRITICAL, f"Mode change to {p.mission_mode} failed: init failed")
            return FAILED
        if (p.start_arms if arm is None else arm) and not self._try_arm():
            return DENIED
        self.mode = p.mission_mode
        self._replace_ops()
        if self.mission_state == MS_COMPLETE and first is None:
            self.outbox.append(("current",))
            return ACCEPTED
        self.mission_state = MS_ACTIVE
        self._begin_item(self.current)
        return ACCEPTED

    def set_current(self, seq: int) -> int:
        if not 0 <= seq < len(self.mission):
            return DENIED
        self.current = seq
        self.current_unset = False
        if self.mode == self.p.mission_mode and self.mission_valid:
            self.mission_state = MS_ACTIVE
            self._replace_ops()
            self._begin_item(seq)
        elif self.mission_state == MS_COMPLETE:
            self.mission_state = MS_PAUSED
        self.outbox.append(("current",))
        return ACCEPTED

    def _pause_mission(self) -> None:
        if self.mission_state == MS_ACTIVE:
            self.mission_state = MS_PAUSED

    def _next_is_takeoff(self, j: int) -> bool:
        """The first item from ``j`` on that is not a NAV_DELAY is a NAV_TAKEOFF (ArduPilot's test)."""
        for it in self.mission[j:]:
            if it.command != NAV_DELAY:
                return it.command == NAV_TAKEOFF
        return False

    # ------------------------------------------------------------------ flying the items
    def _begin_item(self, i: int) -> None:
        if i >= len(self.mission):
            self._mission_finished()
            return
        self.current = i
        self.current_unset = False
        self.outbox.append(("current",))
        it = self.mission[i]
        cmd = it.command
        ops = self._ops
        flies = cmd == NAV_TAKEOFF or (cmd in POSITION_COMMANDS and it.rel_alt > 1e-6)
        if flies and not self.armed:
            self._blocked = i  # waits on the ground until the vehicle is armed
            return
        if cmd == NAV_TAKEOFF:
            alt = it.rel_alt if it.rel_alt > 0 else self.takeoff_alt
            ground = self.alt <= 1e-6
            self._queue_goto(it.local, alt, "takeoff" if ground else "", self.v_takeoff if ground else 0.0)
            ops.append(Op("call", fn=lambda: self._reached(i)))
        elif cmd in POSITION_COMMANDS:
            self._begin_position(i, it)
        elif cmd == NAV_DELAY:
            self._begin_delay(i, it)
        elif cmd in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
            if self.alt > 1e-6:
                self._queue_land(it.local if cmd == NAV_LAND else self.home, lambda: self._mission_landed(i))
            else:
                ops.append(Op("call", fn=lambda: self._mission_landed(i)))
        else:  # DO_CHANGE_SPEED (other commands are refused at upload)
            if cmd == DO_CHANGE_SPEED:
                self.change_speed(int(it.param1), it.param2)
            ops.append(Op("call", fn=lambda: self._reached(i)))

    def _begin_position(self, i: int, it: MissionItem) -> None:
        """NAV_WAYPOINT / NAV_LOITER_TIME / NAV_LOITER_UNLIM: go there, then hold (timer from arrival);
        reached once the hold is over (NAV_LOITER_UNLIM: on arrival)."""
        ops = self._ops
        self._queue_goto(it.local, it.rel_alt, tag="takeoff" if self.alt <= 1e-6 else "")
        if it.command == NAV_LOITER_UNLIM:
            ops.append(Op("call", fn=lambda: self.outbox.append(("reached", i))))
            ops.append(Op("wait", 0.0, math.inf))
            return
        hold = max(0.0, it.param1) if math.isfinite(it.param1) else 0.0
        if hold > 0.0:
            ops.append(Op("wait", fn=lambda h=hold: self.t + h))
        ops.append(Op("call", fn=lambda: self._reached(i)))

    def _begin_delay(self, i: int, it: MissionItem) -> None:
        """NAV_DELAY: wait where the vehicle is (PX4 sinks at its descent speed in the air)."""
        ops = self._ops
        end = self._delay_until(it)
        if self.p.air_delay_sinks and self.alt > 1e-6:
            ops.append(Op("vert", max(0.0, self.alt - self.v_dn * (end - self.t))))
        ops.append(Op("wait", fn=lambda: max(self.t, end)))
        ops.append(Op("call", fn=lambda: self._reached(i)))

    def _mission_landed(self, i: int) -> None:
        """A NAV_LAND (or RTL) item landed (touched down, then the land detector): the personality
        decides whether the mission goes on, or the vehicle disarms."""
        p = self.p
        goes_on = not p.land_disarms or (
            int(self.params.get(p.continue_param)) & p.continue_bit and self._next_is_takeoff(i + 1)
        )

        def done() -> None:
            if goes_on:
                if p.ground_disarm:
                    self._disarm_after(self.params.get(p.ground_disarm), "Disarming motors")
                self._reached(i)
            elif self.armed:
                self._disarm("Disarming motors")

        self._ops.append(Op("call", fn=done))

    def _mission_finished(self) -> None:
        self.mission_state = MS_COMPLETE
        self.outbox.append(("current",))
        self._say(SEV_INFO, "Mission finished")
        p = self.p
        delay = self.params.get(p.final_land_disarm) if p.final_land_disarm else 0.0
        if delay > 0.0 and self.armed and self.on_ground:  # in the motion queue: a take-off cancels it
            gen = self._ground_gen

            def disarm() -> None:
                if gen == self._ground_gen and self.armed and self.on_ground:
                    self._disarm("Disarmed by landing")

            self._ops.append(Op("wait", fn=lambda: self.t + delay))
            self._ops.append(Op("call", fn=disarm))

    def _reached(self, i: int) -> None:
        ev = ("reached", i)
        last = self._last_reached
        if (
            self.p.reached_last_of_instant
            and last is not None
            and last[0] == self.t
            and last[1] in self.outbox
        ):
            self.outbox[self.outbox.index(last[1])] = ev  # PX4 reports the last item done in a cycle
        else:
            self.outbox.append(ev)
        self._last_reached = (self.t, ev)
        self._next(i)

    def _next(self, i: int) -> None:
        if self.mission_state != MS_ACTIVE or self.current != i:
            return
        if not self.mission[i].autocontinue:
            return  # hold here until told otherwise
        self._begin_item(i + 1)

    def _delay_until(self, it: MissionItem) -> float:
        """When a NAV_DELAY that begins now ends: param1 seconds, or (ArduPilot, param1 <= 0) the next
        hh:mm:ss of the vehicle's UTC (the simulated day's local 00:00 in UTC + simulated time)."""
        p1 = it.param1 if math.isfinite(it.param1) else 0.0
        if not self.p.time_of_day_delay:
            return self.t + max(0.0, p1)  # PX4: only seconds; a time of day completes at once
        if p1 > 0.0:
            wait = p1
        else:
            utc_tod = (self.t + site_midnight_unix(self.s.site.date, self.s.site.timezone)) % 86400.0
            wait = utc_wait_s(utc_tod, *(delay_field(v) for v in (it.param2, it.param3, it.param4)))
        if self.p.delay_text:
            self._say(SEV_INFO, f"Delaying {int(wait)} sec")
        return self.t + wait
