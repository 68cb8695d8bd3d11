"""One emulated UAV: kinematics, with the paper's energy model integrated exactly
(:class:`twin.model.energy.Energy`); what it decides to do (commands, arming, the mission executor) is
:class:`twin.emulator.autopilot.Autopilot`, as its personality (PX4 or ArduPilot,
:mod:`twin.emulator.personality`) says.  No networking here (see ``twin.emulator.link``).

Motion is a queue of primitive operations, each with a constant power draw:

* ``vert``  - climb at v_up / descend at v_dn (or the op's own speed: a landing's last metres) to
  an altitude (power ``total_power(s, 0, +-v)``)
* ``level`` - fly level at v_lv to (x, y) (power ``total_power(s, v_lv, 0)``)
* ``wait``  - hold until a time (hover power in the air, 0 on the ground; solar harvest when
  holding within 1 m of the charging level, exact via ``harvest_energy``)
* ``call``  - run a callback (mission bookkeeping, disarm after touchdown)

Timers (:meth:`Vehicle._schedule`: scheduled faults, auto-disarms) run at their exact instant.
The speeds are the personality's speed parameters (:mod:`twin.emulator.params`), which default to the
scenario's ``airframe.v_up / v_dn / v_lv``.

With no operation queued the vehicle holds where it is.  :meth:`Vehicle.advance` walks the
queue to a simulated time, integrating energy per phase exactly: the hold-at-charge phase is
split where the net power (harvest - hover) changes sign (``charge_window``, hour edges when
the scenario has cloud factors), so clipping the battery at capacity at the end of each piece
is exact.  A battery that reaches zero stops at zero at the exact instant, and the vehicle
fails safe: it lands (the energy it still spends is counted in ``deficit_wh``), reports a
STATUSTEXT and keeps a health flag.

Times are simulated seconds since 00:00 UTC of the scenario date; positions are ENU metres
about the scenario origin; ``alt`` is metres above the ground (flat ground at ``levels.ground``).
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Callable, Sequence

from uav_twin.twin.emulator.autopilot import Autopilot
from uav_twin.twin.emulator.mission import (  # noqa: F401  (re-exported: the vehicle's vocabulary)
    ACCEPTED,
    DENIED,
    DO_CHANGE_SPEED,
    FAILED,
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    MS_ACTIVE,
    MS_COMPLETE,
    MS_NO_MISSION,
    MS_NOT_STARTED,
    MS_PAUSED,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    SEV_CRITICAL,
    SEV_INFO,
    SEV_NOTICE,
    SEV_WARNING,
    SUPPORTED_MISSION_COMMANDS,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    MissionItem,
    Op,
    hms,
)
from uav_twin.twin.emulator.params import ParamTable
from uav_twin.twin.emulator.personality import Personality, personality
from uav_twin.twin.model import physics as ph
from uav_twin.twin.model.energy import Energy, critical_times
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import Scenario

LEVEL_TOL_M = 1.0  # a vehicle is "at" a level within this many metres
#: how long moves take: "ideal" (the paper's: distance / speed) or "autopilot" (plus what the
#: personality's autopilot takes: spin-up, settling, the start of a landing; ``Timing``)
TIMINGS = ("ideal", "autopilot")
_EPS_T = 1e-9


class Vehicle(Energy, Autopilot):
    """One UAV of the fleet.  ``index`` is 0-based (sysid = index + 1); it starts at simulated ``t0``
    with ``initial_wh`` (default the scenario's ``battery.initial_wh``) on the ground at its home;
    ``autopilot``: the personality (``"px4"``, ``"ardupilot"`` or a :class:`Personality`);
    ``params``: parameters set before it starts (name -> value in the autopilot's unit)."""

    def __init__(
        self,
        s: Scenario,
        index: int,
        t0: float = 0.0,
        autopilot: str | Personality = "px4",
        initial_wh: float | None = None,
        params: dict[str, float] | Sequence[tuple[str, float]] = (),
        timing: str = "ideal",
    ):
        self.s = s
        self.p = personality(autopilot)
        if timing not in TIMINGS:
            raise UavTwinError(f"--timing: expected one of {', '.join(TIMINGS)}, got {timing!r}")
        #: what moves take beyond distance / speed: the autopilot's, or the paper's (``ideal``)
        self.timing = self.p.timing if timing == "autopilot" else self.p.timing.ideal()
        self.index = index
        self.sysid = index + 1
        self.home = s.home_xy(index)
        self.x, self.y = self.home
        self.alt = 0.0
        self.t = float(t0)
        self.cap = float(s.battery.capacity_wh)
        self.initial_wh = float(s.battery.initial_wh if initial_wh is None else initial_wh)
        self.battery_wh = min(self.initial_wh, self.cap)
        self.armed = False
        self.mode = self.p.boot_mode
        self.failed = False  # battery ran empty
        self.used_wh = 0.0  # energy drawn from the battery
        self.harvested_wh = 0.0  # solar energy stored in the battery (after clipping)
        self.spilled_wh = 0.0  # solar energy lost because the battery was full
        self.deficit_wh = 0.0  # energy needed after the battery ran empty (failsafe landing)
        # injected faults (MAV_CMD_INJECT_FAILURE or scheduled, see inject_* and schedule_fault)
        self.battery_fault = ""  # "" | "off" | "capacity"
        self.no_climb = False  # motor fault: climbs are refused, the vehicle keeps its altitude
        self.fault_lost_wh = 0.0  # stored energy lost to capacity faults
        self.faults_applied: list[tuple[float, str]] = []  # (sim t, what) for each fault applied
        self._timers: list[tuple[float, int, Callable[[], None]]] = []  # (t, n, fn), a heap
        self._n_timers = 0
        self.params = ParamTable(self.p, s, self.home[0])
        for name, value in dict(params).items():
            if name not in self.params:
                raise UavTwinError(f"params: {name} is not a {self.p.name} parameter of the twin")
            self.params.set(name, float(value))
        self._apply_params()
        self._init_autopilot()
        self.outbox: list[tuple] = []  # ('text', severity, str) | ('current',) | ('reached', seq)
        self.rate_changed = False
        self._ops: deque[Op] = deque()
        self._op_start = (0.0, 0.0, 0.0, 0.0)  # (t, x, y, alt) where the running op began
        self._hover = ph.hover_power(s)
        self._powers: dict[tuple[float, float], float] = {}
        self._charge_alt = s.levels.charge
        self._heights = s.heights
        self._crit = critical_times(s, self._hover)
        self._vel = (0.0, 0.0, 0.0)  # current ENU velocity, m/s
        self.heading = 0.0  # rad from north, clockwise (the last direction of level flight)
        self.power_w = 0.0  # power drawn in the current phase
        self.harvesting = False
        self._p_harv_t = -1.0
        self._p_harv = 0.0

    # ------------------------------------------------------------------ state views
    @property
    def level(self) -> int | None:
        """0 / 1 / 2 when holding at (within 1 m of) a level, None in transit."""
        if self._vel != (0.0, 0.0, 0.0):
            return None
        for k, h in enumerate(self._heights):
            if abs(self.alt - (h - self._heights[0])) <= LEVEL_TOL_M:
                return k
        return None

    @property
    def vertical(self) -> bool:
        """True while changing altitude (telemetry then streams at 1 s simulated)."""
        return self._vel[2] != 0.0

    @property
    def velocity(self) -> tuple[float, float, float]:
        return self._vel

    @property
    def on_ground(self) -> bool:
        return self.alt <= 1e-6 and self._vel[2] <= 0.0

    @property
    def landed_state(self) -> int:
        op = self._ops[0] if self._ops else None
        # a climb or descent under way; a spin-up, settling or land detector under way or due now
        if op is not None and ((op.kind == "vert" and op.started) or op.kind == "wait"):
            if op.tag == "takeoff":
                return LANDED_TAKEOFF
            if op.tag == "land":
                return LANDED_LANDING
        if self.alt <= 1e-6 and self._vel[2] == 0.0:
            return LANDED_ON_GROUND
        return LANDED_IN_AIR

    def harvest_power_now(self) -> float:
        """Solar power being harvested now, W (0 unless holding at the charging level)."""
        if not self._at_charge_holding():
            return 0.0
        if self._p_harv_t != self.t:
            self._p_harv_t = self.t
            self._p_harv = float(ph.harvest_power(self.s, self.t / 3600.0))
        return self._p_harv

    # ------------------------------------------------------------------ simulation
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
        self._op_start = (self.t, self.x, self.y, self.alt)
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
            self.harvesting = False
            self.t = t1
            return
        harvest = self._at_charge_holding()
        self.harvesting = harvest
        te = self._spend(t0, t1, self._hover, harvest)
        if te is not None:
            self.t = te
            self._on_empty()
            return
        self.t = t1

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

    # ------------------------------------------------------------------ injected faults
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

    # ------------------------------------------------------------------ motion primitives
    def _apply_params(self) -> None:
        """The speeds of the personality's speed parameters (m/s; a zero or negative one: the
        scenario's), the landing's low speed and the altitude below which it applies."""
        p, si, af = self.p, self.params.si, self.s.airframe
        self.v_up = si(p.climb_param) if si(p.climb_param) > 0 else af.v_up
        self.v_dn = si(p.descent_param) if si(p.descent_param) > 0 else af.v_dn
        self.v_lv = si(p.level_param) if si(p.level_param) > 0 else af.v_lv
        high = si(p.land_high_param) if p.land_high_param else 0.0
        self.v_land_high = high if high > 0 else self.v_dn
        low = si(p.land_param)
        # within 1 cm/s of the high speed: the same speed (an integer cm/s cannot hold it exactly)
        self.v_land = self.v_land_high if low <= 0 or abs(low - self.v_land_high) < 0.01 else low
        self.land_alt_low = max(0.0, si(p.land_alt_param))
        tko = si(p.takeoff_speed_param) if p.takeoff_speed_param else 0.0
        self.v_takeoff = tko if tko > 0 else self.v_up
        self.takeoff_ramp_s = max(0.0, si(p.takeoff_ramp_param)) if p.takeoff_ramp_param else 0.0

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
