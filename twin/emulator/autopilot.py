"""The autopilot logic of one emulated UAV: commands, modes, arming and disarming (the auto-disarms), as
the vehicle's personality (:mod:`twin.emulator.personality`: PX4 or ArduPilot) says.

:class:`Autopilot` is the part of :class:`twin.emulator.vehicle.Vehicle` that decides *what* the vehicle
does on a command; the mission executor is :class:`twin.emulator.autopilot_mission.MissionExecutor`, and
the vehicle's motion (the queue of operations, :class:`Op`) carries both out.  Everything here runs at
the vehicle's simulated time; timed events (auto-disarm, the land detector) are timers that the
vehicle fires at their exact instant.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

from uav_twin.twin.emulator.mission import (
    ACCEPTED,
    DENIED,
    FAILED,
    MS_ACTIVE,
    SEV_CRITICAL,
    SEV_INFO,
    SEV_WARNING,
    UNSUPPORTED,
    Op,
)
from uav_twin.twin.emulator.params import ParamTable
from uav_twin.twin.emulator.personality import Personality, Timing


class Autopilot:
    """Commands, modes and arming of :class:`twin.emulator.vehicle.Vehicle` (a mixin: the vehicle owns
    the state named below; :meth:`_init_autopilot` sets up arming's own)."""

    p: Personality
    timing: Timing
    params: ParamTable
    t: float
    alt: float
    armed: bool
    failed: bool
    no_climb: bool
    mode: str
    home: tuple[float, float]
    v_up: float
    v_dn: float
    v_lv: float
    v_takeoff: float
    outbox: list[tuple]
    rate_changed: bool
    mission: list
    mission_state: int
    mission_valid: bool
    _blocked: int | None
    _ops: deque[Op]
    on_ground: bool
    _set_vel: Callable[[float, float, float], None]
    _schedule: Callable[[float, Callable[[], None]], None]
    _apply_params: Callable[[], None]
    _queue_land: Callable[..., None]
    _queue_goto: Callable[..., None]
    _pause_mission: Callable[[], None]
    _begin_item: Callable[[int], None]
    start_mission: Callable[..., int]

    def _init_autopilot(self) -> None:
        """Never armed yet."""
        self.armed_at = -math.inf  # simulated s of the last arming
        self._ground_gen = 0  # bumped at every arm, disarm and take-off: stale timers do nothing

    def _say(self, severity: int, text: str) -> None:
        if text:
            self.outbox.append(("text", severity, text))

    @property
    def takeoff_alt(self) -> float:
        """MIS_TAKEOFF_ALT (PX4), m; 2.5 where the table has no such parameter."""
        return max(0.0, self.params.get("MIS_TAKEOFF_ALT", 2.5))

    @takeoff_alt.setter
    def takeoff_alt(self, value: float) -> None:
        if "MIS_TAKEOFF_ALT" in self.params:
            self.params.set("MIS_TAKEOFF_ALT", max(0.0, float(value)))

    def set_param(self, name: str, value: float) -> list[tuple[str, float, str]]:
        """Set a parameter (see :meth:`twin.emulator.params.ParamTable.set`); speeds take effect at once."""
        out = self.params.set(name, value)
        self._apply_params()
        for _name, _value, text in out[1:]:
            self._say(SEV_CRITICAL, text)
        return out

    # ------------------------------------------------------------------ arming
    def _try_arm(self) -> bool:
        if self.armed:
            return True
        if self.failed:
            self._say(SEV_CRITICAL, "Arming denied: battery empty")
            return False
        self.armed = True
        self.armed_at = self.t
        self._ground_gen += 1
        self._say(SEV_INFO, self.p.arm_text)
        self._arm_timers()
        if self._blocked is not None and self.mode == self.p.mission_mode:
            i, self._blocked = self._blocked, None
            self._begin_item(i)
        return True

    def _arm_timers(self) -> None:
        """At arming: PX4's preflight auto-disarm, ArduPilot's on-the-ground auto-disarm."""
        p = self.p
        if p.preflight_disarm:
            self._disarm_after(self.params.get(p.preflight_disarm), "Disarmed by auto preflight disarming")
        if p.ground_disarm and self.on_ground:
            self._disarm_after(self.params.get(p.ground_disarm), "Disarming motors")

    def _disarm_after(self, delay_s: float, text: str) -> None:
        """Disarm ``delay_s`` s from now (<= 0: never) unless the vehicle takes off or is re-armed."""
        if not delay_s > 0.0:
            return
        gen = self._ground_gen

        def fire() -> None:
            if gen == self._ground_gen and self.armed and self.on_ground:
                self._disarm(text)

        self._schedule(self.t + delay_s, fire)

    def _on_liftoff(self) -> None:
        """A climb starts from the ground: the pending auto-disarms no longer apply."""
        self._ground_gen += 1

    def _disarm(self, text: str) -> None:
        """Disarm; ArduPilot then restarts the mission at its first item (still in AUTO)."""
        self.armed = False
        self._ground_gen += 1
        self._say(SEV_INFO, text)
        p = self.p
        if self.mode in p.disarm_leaves and self.on_ground:
            self.mode = p.hold_mode
        if p.disarm_resets_mission and self.mode == p.mission_mode and self.mission_valid and self.mission:
            self._replace_ops()
            self.mission_state = MS_ACTIVE
            self._begin_item(p.first_item)

    def _touchdown(self) -> None:
        if self.armed:
            self._disarm(self.p.land_disarm_text)

    # ------------------------------------------------------------------ commands
    def arm(self, arm: bool, force: bool = False) -> int:
        if arm:
            if self.armed:
                return ACCEPTED
            if self.mode in self.p.unarmable_modes:
                self._say(SEV_CRITICAL, self.p.unarmable_text)
                return FAILED
            if not self._try_arm():
                return DENIED
            if self.on_ground and self.p.modes[self.mode].role == "takeoff":  # PX4: AUTO.TAKEOFF flies now
                self.takeoff(None)
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not self.on_ground and not force:
            self._say(SEV_WARNING, "Disarming denied: not landed")
            return DENIED
        self._disarm("Disarmed")
        return ACCEPTED

    def takeoff(self, alt: float | None = None, climb: bool = True) -> int:
        """Take off to ``alt`` m above home (None: MIS_TAKEOFF_ALT); ``climb`` False: a take-off the
        autopilot accepts and never flies (it waits in the take-off mode, see
        :attr:`twin.emulator.personality.Personality.far_takeoff_stays`).  Disarmed: PX4 goes to its
        take-off mode on the ground (ACCEPTED), ArduPilot answers FAILED."""
        if not self.armed:
            if self.p.takeoff_disarmed == ACCEPTED:
                self._pause_mission()
                self._replace_ops()
                self.mode = self.p.takeoff_mode
            return self.p.takeoff_disarmed
        if self.no_climb:
            self._say(SEV_WARNING, "Takeoff denied: motor failure")
            return DENIED
        self._pause_mission()
        self._replace_ops()
        self.mode = self.p.takeoff_mode
        if not climb:
            return ACCEPTED
        target = self.takeoff_alt if alt is None or not math.isfinite(alt) else alt
        self._queue_goto(None, target, tag="takeoff", speed=self.v_takeoff)
        self._ops.append(Op("call", fn=lambda: self._set_mode_quiet(self.p.after_takeoff_mode)))
        return ACCEPTED

    def land(self) -> int:
        self._pause_mission()
        self._replace_ops()
        self.mode = self.p.land_mode
        self._queue_land(None, self._touchdown)
        return ACCEPTED

    def return_to_launch(self) -> int:
        self._pause_mission()
        self._replace_ops()
        self.mode = self.p.rtl_mode
        if self.alt > 1e-6:
            self._queue_land(self.home, self._touchdown)
        return ACCEPTED

    def hold(self, mode: str | None = None) -> int:
        self._pause_mission()
        self._replace_ops()
        self.mode = mode or self.p.hold_mode
        return ACCEPTED

    def set_mode(self, mode: str) -> int:
        """Switch to the personality's mode ``mode``; the mode's role says what that does."""
        m = self.p.modes.get(mode)
        if m is None:
            return UNSUPPORTED
        run: dict[str, Callable[[], int]] = {
            "mission": lambda: self.start_mission(None, arm=False),
            "takeoff": lambda: self.takeoff(None),
            "land": self.land,
            "rtl": self.return_to_launch,
        }
        return run[m.role]() if m.role in run else self.hold(mode)

    def _set_mode_quiet(self, mode: str) -> None:
        self.mode = mode

    def change_speed(self, kind: int, speed: float) -> int:
        """DO_CHANGE_SPEED: kind 0/1 level, 2 climb, 3 descent; speed -1 no change, -2 default."""
        if not math.isfinite(speed) or speed == -1.0:
            return ACCEPTED
        attr = {0: "v_lv", 1: "v_lv", 2: "v_up", 3: "v_dn"}.get(kind)
        if attr is None:
            return DENIED
        if speed == -2.0 or speed <= 0.0:
            self._apply_params()
        else:
            setattr(self, attr, speed)
        return ACCEPTED

    def _replace_ops(self) -> None:
        self._ops.clear()
        self._set_vel(0.0, 0.0, 0.0)
        self.rate_changed = True
        self._blocked = None
