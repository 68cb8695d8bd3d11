"""What one emulated UAV does when something fails: the battery runs empty (failsafe landing), or a
fault is injected (MAV_CMD_INJECT_FAILURE, or scheduled: :class:`twin.emulator.faults.VehicleFault`).

:class:`Failsafe` is the part of :class:`twin.emulator.vehicle.Vehicle` that applies them (a mixin: the
vehicle owns the state named below).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

from uav_twin.twin.emulator.mission import (
    ACCEPTED,
    DENIED,
    MS_ACTIVE,
    MS_PAUSED,
    SEV_CRITICAL,
    SEV_INFO,
    UNSUPPORTED,
    Op,
    hms,
)
from uav_twin.twin.emulator.personality import Personality


class Failsafe:
    """The failsafe and the injected faults of :class:`twin.emulator.vehicle.Vehicle` (a mixin: the
    vehicle owns the state named below; :meth:`_init_faults` sets up the faults' own)."""

    p: Personality
    t: float
    alt: float
    cap: float
    battery_wh: float
    failed: bool
    mode: str
    mission_state: int
    outbox: list[tuple]
    _ops: deque[Op]
    _set_vel: Callable[[float, float, float], None]
    _schedule: Callable[[float, Callable[[], None]], None]
    _queue_land: Callable[..., None]
    _touchdown: Callable[[], None]

    def _init_faults(self) -> None:
        """No fault applied yet."""
        self.battery_fault = ""  # "" | "off" | "capacity"
        self.no_climb = False  # motor fault: climbs are refused, the vehicle keeps its altitude
        self.fault_lost_wh = 0.0  # stored energy lost to capacity faults
        self.faults_applied: list[tuple[float, str]] = []  # (sim t, what) for each fault applied

    def _on_empty(self, what: str = "Battery empty") -> None:
        """The battery reached zero: failsafe landing, STATUSTEXT, health flag."""
        self.battery_wh = 0.0
        self.failed = True
        self.outbox.append(("text", SEV_CRITICAL, f"{what} at {hms(self.t)}: failsafe landing"))
        self.outbox.append(("battery",))
        if self.mission_state == MS_ACTIVE:
            self.mission_state = MS_PAUSED
        self._ops.clear()
        self._set_vel(0.0, 0.0, 0.0)
        self.mode = self.p.land_mode
        self._queue_land(None, self._touchdown)

    def inject(self, kind: str, value: float = 0.0) -> int:
        """Apply a fault now.  ``kind``: ``battery_off`` (the battery fails: failsafe landing),
        ``capacity`` (capacity and stored energy drop to the fraction ``value`` in (0, 1]),
        ``motor_off`` (climbs refused; a climb in progress stops where it is), ``motor_ok``.
        Returns a MAV_RESULT."""
        if kind == "battery_off":
            if not self.failed:
                self.battery_fault = "off"
                self.fault_lost_wh += self.battery_wh
                self._on_empty("Battery failure (injected)")
        elif kind == "capacity":
            if not (math.isfinite(value) and 0.0 < value <= 1.0):
                return DENIED
            lost = self.battery_wh * (1.0 - value)
            self.cap *= value
            self.battery_wh -= lost
            self.fault_lost_wh += lost
            self.battery_fault = self.battery_fault or "capacity"
            self.outbox.append(
                ("text", SEV_CRITICAL, f"Battery capacity dropped to {100 * value:.0f} % at {hms(self.t)}")
            )
            self.outbox.append(("battery",))
        elif kind == "motor_off":
            self.no_climb = True
            op = self._ops[0] if self._ops else None
            if op is not None and op.kind == "vert" and op.started and op.a > self.alt:
                op.a = self.alt  # stop the climb here
            self.outbox.append(("text", SEV_CRITICAL, f"Motor failure at {hms(self.t)}: cannot climb"))
        elif kind == "motor_ok":
            if self.no_climb:
                self.no_climb = False
                self.outbox.append(("text", SEV_INFO, "Motor failure cleared"))
        else:
            return UNSUPPORTED
        self.faults_applied.append((self.t, kind if kind != "capacity" else f"capacity={value:g}"))
        return ACCEPTED

    def schedule_fault(self, t: float, kind: str, value: float = 0.0) -> None:
        """Apply :meth:`inject` ``(kind, value)`` at simulated time ``t`` (s), exactly."""
        self._schedule(t, lambda: self.inject(kind, value))
