"""The motion of one emulated UAV: a queue of primitive operations, each with a constant power draw,
walked to a simulated time with the battery integrated exactly per phase.

* ``vert``  - climb at v_up / descend at v_dn (or the op's own speed: a landing's last metres) to
  an altitude (power ``total_power(s, 0, +-v)``)
* ``level`` - fly level at v_lv to (x, y) (power ``total_power(s, v_lv, 0)``)
* ``wait``  - hold until a time (hover power in the air, 0 on the ground; solar harvest when
  holding within 1 m of the charging level, exact via ``harvest_energy``)
* ``call``  - run a callback (mission bookkeeping, disarm after touchdown)

Timers (:meth:`Motion._schedule`: scheduled faults, auto-disarms) run at their exact instant.

With no operation queued the vehicle holds where it is.  :meth:`Motion.advance` walks the
queue to a simulated time, integrating energy per phase exactly (:class:`twin.model.energy.Energy`):
the hold-at-charge phase is split where the net power (harvest - hover) changes sign
(``charge_window``, hour edges when the scenario has cloud factors), so clipping the battery at
capacity at the end of each piece is exact.  A battery that reaches zero stops at zero at the exact
instant and the failsafe takes over (:class:`twin.emulator.failsafe.Failsafe`).

:class:`Motion` is the part of :class:`twin.emulator.vehicle.Vehicle` that moves it (a mixin: the
vehicle owns the state named below).  Times are simulated seconds since 00:00 UTC of the scenario
date; positions are ENU metres about the scenario origin; ``alt`` is metres above the ground.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Callable

from uav_twin.twin.emulator.mission import SEV_WARNING, Op
from uav_twin.twin.emulator.personality import Timing
from uav_twin.twin.model import physics as ph
from uav_twin.twin.model.energy import critical_times
from uav_twin.twin.model.scenario import Scenario

LEVEL_TOL_M = 1.0  # a vehicle is "at" a level within this many metres
_EPS_T = 1e-9


class Motion:
    """The motion queue and timers of :class:`twin.emulator.vehicle.Vehicle` (a mixin: the vehicle owns
    the state named below; :meth:`_init_motion` sets up the queue's own)."""

    s: Scenario
    timing: Timing
    t: float
    x: float
    y: float
    alt: float
    failed: bool
    no_climb: bool
    armed_at: float
    outbox: list[tuple]
    v_up: float
    v_dn: float
    v_lv: float
    v_land: float
    v_land_high: float
    land_alt_low: float
    takeoff_ramp_s: float
    _spend: Callable[[float, float, float, bool], float | None]
    _on_empty: Callable[[], None]
    _on_liftoff: Callable[[], None]

    def _init_motion(self) -> None:
        """Nothing queued, no timers, at rest; the powers and the day's charge-window edges cached."""
        s = self.s
        self._timers: list[tuple[float, int, Callable[[], None]]] = []  # (t, n, fn), a heap
        self._n_timers = 0
        self.rate_changed = False
        self._ops: deque[Op] = deque()
        self._hover = ph.hover_power(s)
        self._powers: dict[tuple[float, float], float] = {}
        self._charge_alt = s.levels.charge
        self._heights = s.heights
        self._crit = critical_times(s, self._hover)
        self._vel = (0.0, 0.0, 0.0)  # current ENU velocity, m/s
        self.heading = 0.0  # rad from north, clockwise (the last direction of level flight)
        self.power_w = 0.0  # power drawn in the current phase

    @property
    def vertical(self) -> bool:
        """True while changing altitude (telemetry then streams at 1 s simulated)."""
        return self._vel[2] != 0.0

    # ------------------------------------------------------------------ walking the queue
    def advance(self, t_target: float, stop_on_rate: bool = False) -> float:
        """Run to simulated time ``t_target``; returns the time reached.

        Timers (scheduled faults, auto-disarms: :meth:`_schedule`) run at their exact instant.
        """
        timers = self._timers
        while timers and timers[0][0] <= t_target + _EPS_T:
            tf = timers[0][0]
            if self.t < tf - _EPS_T:
                r = self._advance(tf, stop_on_rate)
                if r < tf - _EPS_T:
                    return r  # stopped where a vertical move started or ended
            heapq.heappop(timers)[2]()
            if stop_on_rate and self.rate_changed:
                return self.t
        return self._advance(t_target, stop_on_rate)

    def _schedule(self, t: float, fn: Callable[[], None]) -> None:
        """Run ``fn`` at simulated time ``t`` (s), exactly (in the order scheduled at equal times)."""
        self._n_timers += 1
        heapq.heappush(self._timers, (max(float(t), self.t), self._n_timers, fn))

    def _advance(self, t_target: float, stop_on_rate: bool = False) -> float:
        """:meth:`advance` without the timers.

        ``rate_changed`` is set when a vertical move starts or ends; with ``stop_on_rate`` the
        run stops right there (the fleet re-grids the telemetry streams, then goes on), and where
        a mission event enters the outbox (so that it is sent stamped with its own instant).
        """
        self.rate_changed = False
        guard = 0
        while self.t < t_target - _EPS_T:
            guard += 1
            if guard > 100000:  # pragma: no cover - a bug, not a state
                raise RuntimeError("vehicle.advance: no progress")
            op = self._ops[0] if self._ops else None
            if op is None:
                self._set_vel(0.0, 0.0, 0.0)
                self._hold(self.t, t_target)
                continue
            if op.kind == "call":
                self._ops.popleft()
                events = len(self.outbox)
                op.fn()  # type: ignore[misc]
                if stop_on_rate and len(self.outbox) > events:
                    return self.t  # an item reached / begun: the fleet sends it at its instant
                continue
            if not op.started:
                started, changed = self._start_op(op)
                if not started:
                    continue  # refused (motor fault)
                if changed and stop_on_rate:
                    return self.t
            if op.kind == "vert":
                if self._run_vert(op, t_target) and stop_on_rate:
                    return self.t
            elif op.kind == "level":
                self._run_level(op, t_target)
            else:  # wait
                t1 = max(self.t, min(op.b, t_target))
                self._hold(self.t, t1)
                if self.t >= op.b - _EPS_T and self._ops and self._ops[0] is op:
                    self._finish_op()
        # bookkeeping due exactly now (touchdown -> disarm, item reached, next item begins)
        for _ in range(10000):
            if not self._ops or self._ops[0].kind != "call":
                break
            self._ops.popleft().fn()  # type: ignore[misc]
        return self.t

    def _start_op(self, op: Op) -> tuple[bool, bool]:
        """Begin ``op`` now: (started, vertical motion changed).  Not started: a climb refused by a
        motor fault (dropped).  ``rate_changed`` is set when the vehicle starts or stops moving
        vertically."""
        kind = op.kind
        if kind == "vert" and self.no_climb and op.a > self.alt + 1e-9:
            self._ops.popleft()  # motor fault: the climb is refused, altitude kept
            self.outbox.append(("text", SEV_WARNING, "Climb refused: motor failure"))
            if self.alt <= 1e-6:  # still on the ground: no level flight either
                while self._ops and self._ops[0].kind == "level":
                    self._ops.popleft()
            return False, False
        if kind == "vert" and op.a > self.alt + 1e-9 and self.alt <= 1e-6:
            self._on_liftoff()
        op.started = True
        if kind == "wait" and op.fn is not None:
            op.b = op.fn()  # until-time computed when the wait begins
        was_vertical = self.vertical
        self._start_vel(op)
        changed = self.vertical != was_vertical
        if changed:
            self.rate_changed = True
        return True, changed

    def _run_vert(self, op: Op, t_target: float) -> bool:
        """Climb or descend toward ``op.a`` until ``t_target``; True when the move just ended."""
        dz = op.a - self.alt
        v = self._vert_speed(op, dz)
        if dz != 0.0:  # (re)set: DO_CHANGE_SPEED may have changed v mid-move
            self._vel = (0.0, 0.0, v if dz > 0 else -v)
        if not self._fly(self.t + abs(dz) / v, self._power(0.0, v if dz > 0 else -v), t_target):
            return False
        moved = self.vertical
        self.alt = op.a
        self._finish_op()
        if moved:
            self.rate_changed = True
        return moved

    def _run_level(self, op: Op, t_target: float) -> None:
        """Fly level toward ``(op.a, op.b)`` until ``t_target``."""
        dx, dy = op.a - self.x, op.b - self.y
        dist = math.hypot(dx, dy)
        if dist > 0.0:
            self._vel = (dx / dist * self.v_lv, dy / dist * self.v_lv, 0.0)
        if self._fly(self.t + dist / self.v_lv, self._power(self.v_lv, 0.0), t_target):
            self.x, self.y = op.a, op.b
            self._finish_op()

    def _fly(self, end: float, p: float, t_target: float) -> bool:
        """Move at the current velocity drawing ``p`` W until ``end`` (the move's end) or ``t_target``;
        True when ``end`` was reached (the caller sets the final position).  A battery that runs
        empty on the way starts the failsafe landing (False)."""
        t1 = min(end, t_target)
        te = self._spend(self.t, t1, p, False)
        if te is not None:
            self._move_to(te)
            self._on_empty()
            return False
        if t1 >= end - _EPS_T:
            self.t = max(self.t, end)
            return True
        self._move_to(t1)
        return False

    def _finish_op(self) -> None:
        self._ops.popleft()
        self._set_vel(0.0, 0.0, 0.0)

    def _vert_speed(self, op: Op, dz: float) -> float:
        """The speed of vertical op ``op`` for a move of ``dz`` m: its own, else climb or descent."""
        return op.b if op.b > 0.0 else (self.v_up if dz > 0 else self.v_dn)

    def _start_vel(self, op: Op) -> None:
        if op.kind == "vert":
            dz = op.a - self.alt
            v = self._vert_speed(op, dz)
            self._set_vel(0.0, 0.0, v if dz > 0 else -v if dz < 0 else 0.0)
        elif op.kind == "level":
            dx, dy = op.a - self.x, op.b - self.y
            d = math.hypot(dx, dy)
            if d > 0:
                self._set_vel(dx / d * self.v_lv, dy / d * self.v_lv, 0.0)
            else:
                self._set_vel(0.0, 0.0, 0.0)
        else:
            self._set_vel(0.0, 0.0, 0.0)

    def _set_vel(self, vx: float, vy: float, vz: float) -> None:
        self._vel = (vx, vy, vz)
        if vx or vy:
            self.heading = math.atan2(vx, vy) % (2.0 * math.pi)

    def _move_to(self, t1: float) -> None:
        dt = t1 - self.t
        vx, vy, vz = self._vel
        self.x += vx * dt
        self.y += vy * dt
        self.alt = max(0.0, self.alt + vz * dt)
        self.t = t1

    def _power(self, v_lv: float, v_vt: float) -> float:
        key = (v_lv, v_vt)
        p = self._powers.get(key)
        if p is None:
            p = float(ph.total_power(self.s, v_lv, v_vt))
            self._powers[key] = p
        return p

    def _at_charge_holding(self) -> bool:
        return (
            self._vel == (0.0, 0.0, 0.0)
            and abs(self.alt - (self._charge_alt - self._heights[0])) <= LEVEL_TOL_M
            and not self.failed
        )

    def _hold(self, t0: float, t1: float) -> None:
        """Hold position from t0 to t1 (hover in the air, nothing on the ground)."""
        if self.alt <= 1e-6:
            self.power_w = 0.0
            self.t = t1
            return
        te = self._spend(t0, t1, self._hover, self._at_charge_holding())
        if te is not None:
            self.t = te
            self._on_empty()
            return
        self.t = t1

    # ------------------------------------------------------------------ queueing moves
    def _queue_goto(
        self, target: tuple[float, float] | None, alt: float, tag: str = "", speed: float = 0.0
    ) -> None:
        """Altitude first (vertical, at ``speed`` m/s; 0: the climb or descent speed), then level
        flight to the target (None = stay); a take-off from the ground waits for the spool-up since
        arming and loses its ramp's share first, and a move settles after it (:class:`Timing`)."""
        timing = self.timing
        alt = max(0.0, alt)
        if alt > self.alt + 1e-6 and self.alt <= 1e-6:  # the spool-up since arming, the take-off ramp
            ramp = timing.ramp_share * self.takeoff_ramp_s
            if timing.spinup_s > 0.0 or ramp > 0.0:
                spooled = lambda: max(self.t, self.armed_at + timing.spinup_s) + ramp  # noqa: E731
                self._ops.append(Op("wait", fn=spooled, tag=tag))
        self._ops.append(Op("vert", alt, speed, tag=tag))
        moves = abs(alt - self.alt) > 1e-6
        if target is not None:
            self._ops.append(Op("level", target[0], target[1]))
            moves = moves or math.hypot(target[0] - self.x, target[1] - self.y) > 1e-6
        if moves:  # settling: a take-off is still one meanwhile
            self._queue_hold(timing.move_s, tag)

    def _queue_land(self, target: tuple[float, float] | None, then: Callable[[], None]) -> None:
        """Level flight to the target (None = here), the descent (above ``land_alt_low`` at
        ``v_land_high``, below it at ``v_land``), then ``then`` once landed: at touchdown plus the
        land detector's time (:class:`Timing`; still landing meanwhile)."""
        if target is not None:
            self._ops.append(Op("level", target[0], target[1]))
        airborne = self.alt > 1e-6
        if airborne:
            self._queue_hold(self.timing.land_start_s, "land")
        if self.v_land != self.v_land_high and self.alt > self.land_alt_low:
            self._ops.append(Op("vert", self.land_alt_low, self.v_land_high, tag="land"))
            self._ops.append(Op("vert", 0.0, self.v_land, tag="land"))
        else:
            v = self.v_land if self.alt <= self.land_alt_low else self.v_land_high
            self._ops.append(Op("vert", 0.0, v, tag="land"))
        if airborne:  # the land detector
            self._queue_hold(self.timing.land_complete_s, "land")
        self._ops.append(Op("call", fn=then))

    def _queue_hold(self, seconds: float, tag: str) -> None:
        """Hold still for ``seconds`` (simulated, from when the hold begins; none when <= 0), in the
        landed state of ``tag`` ("takeoff", "land")."""
        if seconds > 0.0:
            self._ops.append(Op("wait", fn=lambda: self.t + seconds, tag=tag))
