"""One emulated UAV: kinematics, the paper's energy model integrated exactly, and a PX4-like
mission executor with "continue after land".  No networking here (see ``twin.link``).

Motion is a queue of primitive operations, each with a constant power draw:

* ``vert``  - climb at v_up / descend at v_dn to an altitude (power ``total_power(s, 0, +-v)``)
* ``level`` - fly level at v_lv to (x, y) (power ``total_power(s, v_lv, 0)``)
* ``wait``  - hold until a time (hover power in the air, 0 on the ground; solar harvest when
  holding within 1 m of the charging level, exact via ``harvest_energy``)
* ``call``  - run a callback (mission bookkeeping, disarm after touchdown)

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

import bisect
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from uav_twin.twin import physics as ph
from uav_twin.twin.scenario import Scenario

# MAV_CMD values the mission executor supports
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_DELAY = 93
DO_CHANGE_SPEED = 178
SUPPORTED_MISSION_COMMANDS = frozenset(
    {
        NAV_WAYPOINT,
        NAV_LOITER_UNLIM,
        NAV_LOITER_TIME,
        NAV_RETURN_TO_LAUNCH,
        NAV_LAND,
        NAV_TAKEOFF,
        NAV_DELAY,
        DO_CHANGE_SPEED,
    }
)

# MAV_LANDED_STATE
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4
# MISSION_STATE
MS_NO_MISSION, MS_NOT_STARTED, MS_ACTIVE, MS_PAUSED, MS_COMPLETE = 1, 2, 3, 4, 5
# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_SEVERITY
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6

LEVEL_TOL_M = 1.0  # a vehicle is "at" a level within this many metres
_EPS_T = 1e-9


@dataclass
class MissionItem:
    """One mission item as uploaded (raw MAVLink fields) plus its local target.

    ``local`` is the (x, y) target in the ENU frame, or None for lat = lon = 0 ("here").
    ``z`` is metres above home/ground (frames are normalised at upload).
    """

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0
    local: tuple[float, float] | None = None
    rel_alt: float = 0.0


class _Op:
    __slots__ = ("a", "b", "fn", "kind", "started", "tag")

    def __init__(self, kind: str, a: float = 0.0, b: float = 0.0, fn: Callable | None = None, tag: str = ""):
        self.kind = kind
        self.a = a
        self.b = b
        self.fn = fn
        self.started = False
        self.tag = tag


class Vehicle:
    """One UAV of the fleet.  ``index`` is 0-based (sysid = index + 1)."""

    def __init__(self, s: Scenario, index: int, t0: float = 0.0):
        self.s = s
        self.index = index
        self.sysid = index + 1
        self.home = s.home_xy(index)
        self.x, self.y = self.home
        self.alt = 0.0
        self.t = float(t0)
        self.cap = float(s.battery.capacity_wh)
        self.battery_wh = float(s.battery.initial_wh)
        self.armed = False
        self.mode = "AUTO.LOITER"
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
        self._faults: list[tuple[float, int, str, float]] = []  # scheduled (t, n, kind, value), sorted
        af = s.airframe
        self.v_lv, self.v_up, self.v_dn = af.v_lv, af.v_up, af.v_dn
        self.takeoff_alt = 2.5  # MIS_TAKEOFF_ALT (PX4 default)
        self.mission: list[MissionItem] = []
        self.current = 0
        self.mission_state = MS_NO_MISSION
        self.mission_id = 0
        self.outbox: list[tuple] = []  # ('text', severity, str) | ('current',) | ('reached', seq)
        self.rate_changed = False
        self._ops: deque[_Op] = deque()
        self._op_start = (0.0, 0.0, 0.0, 0.0)  # (t, x, y, alt) where the running op began
        self._hover = ph.hover_power(s)
        self._powers: dict[tuple[float, float], float] = {}
        self._charge_alt = s.levels.charge
        self._heights = s.heights
        self._crit = _critical_times(s, self._hover)
        self._vel = (0.0, 0.0, 0.0)  # current ENU velocity, m/s
        self.heading = 0.0  # rad from north, clockwise (the last direction of level flight)
        self.power_w = 0.0  # power drawn in the current phase
        self.harvesting = False
        self._p_harv_t = -1.0
        self._p_harv = 0.0

    # ------------------------------------------------------------------ state views
    @property
    def x_m(self) -> float:
        """East of the scenario origin, m."""
        return self.x

    @property
    def y_m(self) -> float:
        """North of the scenario origin, m."""
        return self.y

    @property
    def alt_m(self) -> float:
        """Above the ground, m."""
        return self.alt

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
        if op is not None and op.kind == "vert" and op.started:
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

        Scheduled faults (:meth:`schedule_fault`) are applied at their exact instant on the way.
        """
        faults = self._faults
        while faults and faults[0][0] <= t_target + _EPS_T:
            tf = faults[0][0]
            if self.t < tf - _EPS_T:
                r = self._advance(tf, stop_on_rate)
                if r < tf - _EPS_T:
                    return r  # stopped where a vertical move started or ended
            _t, _n, kind, value = faults.pop(0)
            self.inject(kind, value)
            if stop_on_rate and self.rate_changed:
                return self.t
        return self._advance(t_target, stop_on_rate)

    def _advance(self, t_target: float, stop_on_rate: bool = False) -> float:
        """:meth:`advance` without the scheduled faults.

        ``rate_changed`` is set when a vertical move starts or ends; with ``stop_on_rate`` the
        run stops right there (the fleet re-grids the telemetry streams, then goes on).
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
            kind = op.kind
            if kind == "call":
                self._ops.popleft()
                op.fn()  # type: ignore[misc]
                continue
            if not op.started:
                if kind == "vert" and self.no_climb and op.a > self.alt + 1e-9:
                    self._ops.popleft()  # motor fault: the climb is refused, altitude kept
                    self.outbox.append(("text", SEV_WARNING, "Climb refused: motor failure"))
                    if self.alt <= 1e-6:  # still on the ground: no level flight either
                        while self._ops and self._ops[0].kind == "level":
                            self._ops.popleft()
                    continue
                op.started = True
                self._op_start = (self.t, self.x, self.y, self.alt)
                if kind == "wait" and op.fn is not None:
                    op.b = op.fn()  # until-time computed when the wait begins
                was_vertical = self.vertical
                self._start_vel(op)
                if self.vertical != was_vertical:
                    self.rate_changed = True
                    if stop_on_rate:
                        return self.t
            if kind == "vert":
                dz = op.a - self.alt
                v = self.v_up if dz > 0 else self.v_dn
                if dz != 0.0:  # (re)set: DO_CHANGE_SPEED may have changed v mid-move
                    self._vel = (0.0, 0.0, v if dz > 0 else -v)
                end = self.t + abs(dz) / v
                p = self._power(0.0, v if dz > 0 else -v)
                t1 = min(end, t_target)
                te = self._spend(self.t, t1, p, False)
                if te is not None:
                    self._move_to(te)
                    self._on_empty()
                    continue
                if t1 >= end - _EPS_T:
                    moved = self.vertical
                    self.alt = op.a
                    self.t = max(self.t, end)
                    self._finish_op()
                    if moved:
                        self.rate_changed = True
                        if stop_on_rate:
                            return self.t
                else:
                    self._move_to(t1)
            elif kind == "level":
                dx, dy = op.a - self.x, op.b - self.y
                dist = math.hypot(dx, dy)
                if dist > 0.0:
                    self._vel = (dx / dist * self.v_lv, dy / dist * self.v_lv, 0.0)
                end = self.t + dist / self.v_lv
                p = self._power(self.v_lv, 0.0)
                t1 = min(end, t_target)
                te = self._spend(self.t, t1, p, False)
                if te is not None:
                    self._move_to(te)
                    self._on_empty()
                    continue
                if t1 >= end - _EPS_T:
                    self.x, self.y = op.a, op.b
                    self.t = max(self.t, end)
                    self._finish_op()
                else:
                    self._move_to(t1)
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

    def _finish_op(self) -> None:
        self._ops.popleft()
        self._set_vel(0.0, 0.0, 0.0)

    def _start_vel(self, op: _Op) -> None:
        if op.kind == "vert":
            dz = op.a - self.alt
            if dz > 0:
                self._set_vel(0.0, 0.0, self.v_up)
            elif dz < 0:
                self._set_vel(0.0, 0.0, -self.v_dn)
            else:
                self._set_vel(0.0, 0.0, 0.0)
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

    # ------------------------------------------------------------------ energy
    def _spend(self, t0: float, t1: float, p: float, harvest: bool) -> float | None:
        """Integrate the battery from t0 to t1 at power ``p`` (W), harvesting if asked.

        Exact: returns the instant the battery reaches zero (it stays at zero), else None.
        """
        self.power_w = p
        if t1 <= t0:
            return None
        if self.failed:
            self.deficit_wh += p * (t1 - t0) / 3600.0
            return None
        if not harvest:
            need = p * (t1 - t0) / 3600.0
            if need <= self.battery_wh:
                self.battery_wh -= need
                self.used_wh += need
                return None
            te = t0 + self.battery_wh * 3600.0 / p
            self.used_wh += self.battery_wh
            self.battery_wh = 0.0
            return te
        s = self.s
        a = t0
        while a < t1:
            b = min(t1, self._next_crit(a))
            h = float(ph.harvest_energy(s, a / 3600.0, b / 3600.0))
            u = p * (b - a) / 3600.0
            e = self.battery_wh + h - u
            if e > self.cap:
                self.spilled_wh += e - self.cap
                self.harvested_wh += h - (e - self.cap)
                e = self.cap
            elif e < 0.0:
                te = self._empty_time(a, b, p)
                self.used_wh += p * (te - a) / 3600.0
                self.harvested_wh += float(ph.harvest_energy(s, a / 3600.0, te / 3600.0))
                self.battery_wh = 0.0
                return te
            else:
                self.harvested_wh += h
            self.used_wh += u
            self.battery_wh = e
            a = b
        return None

    def _next_crit(self, t: float) -> float:
        """The first instant after ``t`` where harvest - hover may change sign (or a day starts)."""
        day = math.floor(t / 86400.0)
        tod = t - day * 86400.0
        crit = self._crit
        i = bisect.bisect_right(crit, tod)
        if i < len(crit):
            return day * 86400.0 + crit[i]
        return (day + 1) * 86400.0

    def _empty_time(self, a: float, b: float, p: float) -> float:
        """Instant in [a, b] where battery + harvest - p*t reaches zero (net rate < 0 there)."""
        e0 = self.battery_wh
        lo, hi = a, b
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            e = e0 + float(ph.harvest_energy(self.s, a / 3600.0, mid / 3600.0)) - p * (mid - a) / 3600.0
            if e > 0.0:
                lo = mid
            else:
                hi = mid
            if hi - lo < 1e-6:
                break
        return hi

    def _on_empty(self, what: str = "Battery empty") -> None:
        """The battery reached zero: failsafe landing, STATUSTEXT, health flag."""
        self.battery_wh = 0.0
        self.failed = True
        self.outbox.append(("text", SEV_CRITICAL, f"{what} at {_hms(self.t)}: failsafe landing"))
        if self.mission_state == MS_ACTIVE:
            self.mission_state = MS_PAUSED
        self._ops.clear()
        self._set_vel(0.0, 0.0, 0.0)
        self.mode = "AUTO.LAND"
        if self.alt > 1e-6:
            self._ops.append(_Op("vert", 0.0, tag="land"))
        self._ops.append(_Op("call", fn=self._touchdown))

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
                ("text", SEV_CRITICAL, f"Battery capacity dropped to {100 * value:.0f} % at {_hms(self.t)}")
            )
        elif kind == "motor_off":
            self.no_climb = True
            op = self._ops[0] if self._ops else None
            if op is not None and op.kind == "vert" and op.started and op.a > self.alt:
                op.a = self.alt  # stop the climb here
            self.outbox.append(("text", SEV_CRITICAL, f"Motor failure at {_hms(self.t)}: cannot climb"))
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
        self._faults.append((float(t), len(self._faults) + len(self.faults_applied), kind, value))
        self._faults.sort()

    # ------------------------------------------------------------------ primitives
    def _touchdown(self) -> None:
        if self.armed:
            self.armed = False
            self.outbox.append(("text", SEV_INFO, "Landing detected, disarmed"))

    def _try_arm(self) -> bool:
        if self.armed:
            return True
        if self.failed:
            self.outbox.append(("text", SEV_CRITICAL, "Arming denied: battery empty"))
            return False
        self.armed = True
        self.outbox.append(("text", SEV_INFO, "Armed"))
        return True

    def _queue_goto(self, target: tuple[float, float] | None, alt: float, tag: str = "") -> None:
        """Altitude first (vertical), then level flight to the target (None = stay)."""
        self._ops.append(_Op("vert", max(0.0, alt), tag=tag))
        if target is not None:
            self._ops.append(_Op("level", target[0], target[1]))

    def _queue_land(self, target: tuple[float, float] | None) -> None:
        if target is not None:
            self._ops.append(_Op("level", target[0], target[1]))
        self._ops.append(_Op("vert", 0.0, tag="land"))
        self._ops.append(_Op("call", fn=self._touchdown))

    def _replace_ops(self) -> None:
        self._ops.clear()
        self._set_vel(0.0, 0.0, 0.0)
        self.rate_changed = True

    # ------------------------------------------------------------------ commands
    def arm(self, arm: bool, force: bool = False) -> int:
        if arm:
            if self.armed:
                return ACCEPTED
            return ACCEPTED if self._try_arm() else DENIED
        if not self.armed:
            return ACCEPTED
        if not self.on_ground and not force:
            self.outbox.append(("text", SEV_WARNING, "Disarming denied: not landed"))
            return DENIED
        self.armed = False
        self.outbox.append(("text", SEV_INFO, "Disarmed"))
        return ACCEPTED

    def takeoff(self, alt: float | None = None) -> int:
        if not self.armed:
            self.outbox.append(("text", SEV_WARNING, "Takeoff denied: disarmed"))
            return DENIED
        if self.no_climb:
            self.outbox.append(("text", SEV_WARNING, "Takeoff denied: motor failure"))
            return DENIED
        self._pause_mission()
        self._replace_ops()
        self.mode = "AUTO.TAKEOFF"
        target = self.takeoff_alt if alt is None or not math.isfinite(alt) else alt
        self._ops.append(_Op("vert", max(0.0, target), tag="takeoff"))
        self._ops.append(_Op("call", fn=lambda: self._set_mode_quiet("AUTO.LOITER")))
        return ACCEPTED

    def land(self) -> int:
        self._pause_mission()
        self._replace_ops()
        self.mode = "AUTO.LAND"
        self._queue_land(None)
        return ACCEPTED

    def return_to_launch(self) -> int:
        self._pause_mission()
        self._replace_ops()
        self.mode = "AUTO.RTL"
        if self.alt > 1e-6:
            self._queue_land(self.home)
        return ACCEPTED

    def hold(self, mode: str = "AUTO.LOITER") -> int:
        self._pause_mission()
        self._replace_ops()
        self.mode = mode
        return ACCEPTED

    def set_mode(self, mode: str) -> int:
        if mode == "AUTO.MISSION":
            return self.start_mission(None)
        if mode == "AUTO.TAKEOFF":
            return self.takeoff(None)
        if mode == "AUTO.LAND":
            return self.land()
        if mode == "AUTO.RTL":
            return self.return_to_launch()
        if mode in ("AUTO.LOITER", "POSCTL", "ALTCTL", "MANUAL", "STABILIZED", "AUTO.READY"):
            return self.hold(mode)
        return UNSUPPORTED

    def _set_mode_quiet(self, mode: str) -> None:
        self.mode = mode

    def change_speed(self, kind: int, speed: float) -> int:
        """DO_CHANGE_SPEED: kind 0/1 level, 2 climb, 3 descent; speed -1 no change, -2 default."""
        af = self.s.airframe
        if not math.isfinite(speed) or speed == -1.0:
            return ACCEPTED
        if kind in (0, 1):
            self.v_lv = af.v_lv if speed == -2.0 else speed
        elif kind == 2:
            self.v_up = af.v_up if speed == -2.0 else speed
        elif kind == 3:
            self.v_dn = af.v_dn if speed == -2.0 else speed
        else:
            return DENIED
        for attr, default in (("v_lv", af.v_lv), ("v_up", af.v_up), ("v_dn", af.v_dn)):
            if getattr(self, attr) <= 0.0:
                setattr(self, attr, default)
        return ACCEPTED

    # ------------------------------------------------------------------ mission
    def set_mission(self, items: list[MissionItem]) -> None:
        """Replace the mission (after a complete upload).  In AUTO.MISSION it restarts at 0."""
        self.mission = list(items)
        self.mission_id = (self.mission_id + 1) & 0xFFFFFFFF
        self.current = 0
        for it in self.mission:
            if it.current:
                self.current = it.seq
                break
        if not self.mission:
            self.mission_state = MS_NO_MISSION
            if self.mode == "AUTO.MISSION":
                self.hold()
            self.outbox.append(("current",))
            return
        self.mission_state = MS_NOT_STARTED
        if self.mode == "AUTO.MISSION":
            self.mission_state = MS_ACTIVE
            self._replace_ops()
            self._begin_item(self.current)
        self.outbox.append(("current",))

    def clear_mission(self) -> None:
        self.set_mission([])

    def start_mission(self, first: int | None, last: int | None = None) -> int:
        """MISSION_START / mode AUTO.MISSION: run from ``first`` (None = resume the current)."""
        if not self.mission:
            self.outbox.append(("text", SEV_WARNING, "Mission start denied: no mission"))
            return DENIED
        if first is not None:
            if not 0 <= first < len(self.mission):
                return DENIED
            self.current = first
        self.mode = "AUTO.MISSION"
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
        if self.mode == "AUTO.MISSION":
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

    def _begin_item(self, i: int) -> None:
        if i >= len(self.mission):
            self.mission_state = MS_COMPLETE
            self.outbox.append(("current",))
            self.outbox.append(("text", SEV_INFO, "Mission finished"))
            return
        self.current = i
        self.outbox.append(("current",))
        it = self.mission[i]
        cmd = it.command
        ops = self._ops
        if cmd == NAV_TAKEOFF:
            if not self._try_arm():
                self._abort_mission()
                return
            alt = it.rel_alt if it.rel_alt > 0 else self.takeoff_alt
            self._queue_goto(it.local, alt, tag="takeoff" if self.alt <= 1e-6 else "")
            ops.append(_Op("call", fn=lambda: self._reached(i)))
        elif cmd in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM):
            if it.rel_alt > 1e-6 and not self._try_arm():
                self._abort_mission()
                return
            self._queue_goto(it.local, it.rel_alt, tag="takeoff" if self.alt <= 1e-6 else "")
            ops.append(_Op("call", fn=lambda: self.outbox.append(("reached", i))))
            if cmd == NAV_LOITER_UNLIM:
                ops.append(_Op("wait", 0.0, math.inf))
                return
            hold = max(0.0, it.param1) if math.isfinite(it.param1) else 0.0
            if hold > 0.0:
                ops.append(_Op("wait", fn=lambda h=hold: self.t + h))
            ops.append(_Op("call", fn=lambda: self._next(i)))
        elif cmd == NAV_DELAY:
            ops.append(_Op("wait", fn=lambda: self._delay_until(it)))
            ops.append(_Op("call", fn=lambda: self._reached(i)))
        elif cmd in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
            if self.alt > 1e-6:
                self._queue_land(it.local if cmd == NAV_LAND else self.home)
            else:
                ops.append(_Op("call", fn=self._touchdown))
            ops.append(_Op("call", fn=lambda: self._reached(i)))
        elif cmd == DO_CHANGE_SPEED:
            self.change_speed(int(it.param1), it.param2)
            ops.append(_Op("call", fn=lambda: self._reached(i)))
        else:  # pragma: no cover - refused at upload
            ops.append(_Op("call", fn=lambda: self._reached(i)))

    def _reached(self, i: int) -> None:
        self.outbox.append(("reached", i))
        self._next(i)

    def _next(self, i: int) -> None:
        if self.mission_state != MS_ACTIVE or self.current != i:
            return
        it = self.mission[i]
        if not it.autocontinue:
            return  # hold here until told otherwise
        self._begin_item(i + 1)

    def _abort_mission(self) -> None:
        self.mission_state = MS_PAUSED
        self._ops.clear()
        self.mode = "AUTO.LOITER"

    def _delay_until(self, it: MissionItem) -> float:
        if it.param1 >= 0.0:
            return self.t + it.param1
        day0 = math.floor(self.t / 86400.0) * 86400.0
        h = max(0.0, it.param2) if math.isfinite(it.param2) else 0.0
        m = max(0.0, it.param3) if math.isfinite(it.param3) else 0.0
        sec = max(0.0, it.param4) if math.isfinite(it.param4) else 0.0
        return max(self.t, day0 + h * 3600.0 + m * 60.0 + sec)


def _hms(t: float) -> str:
    t = max(0.0, t)
    h = int(t // 3600)
    m = int(t % 3600 // 60)
    return f"{h:02d}:{m:02d}:{t % 60:06.3f}"


@lru_cache(maxsize=32)
def _critical_times(s: Scenario, p_hold: float) -> list[float]:
    """Seconds of the day where harvest - p_hold may change sign (and hour edges with clouds)."""
    out: list[float] = [0.0]
    cloudy = bool(s.solar.cloud_factor)
    for h in range(24):
        if cloudy:
            out.append(h * 3600.0)
        t_on, t_off = ph.charge_window(s, p_hold, h)
        for tt in (t_on, t_off):
            if np.isfinite(tt) and h <= tt < h + 1:
                out.append(float(tt) * 3600.0)
    return sorted(set(out))
