"""One emulated UAV, in parts by role, each a class of its own module (mixins: one state, split by file):

* :class:`twin.emulator.motion.Motion`: the queue of moves (climb, descend, fly level, hold, bookkeeping)
  and the timers, walked to a simulated time;
* :class:`twin.model.energy.Energy`: the paper's energy model integrated exactly per phase;
* :class:`twin.emulator.failsafe.Failsafe`: the failsafe landing of an empty battery, injected faults;
* :class:`twin.emulator.autopilot.Autopilot` and :class:`twin.emulator.autopilot_mission.MissionExecutor`:
  what the vehicle decides to do (commands, arming, the mission executor), as its personality (PX4 or
  ArduPilot, :mod:`twin.emulator.personality`) says.

:class:`Vehicle` holds the state and reports it (level, landed state, velocity, harvest power).  The
speeds are the personality's speed parameters (:mod:`twin.emulator.params`), which default to the
scenario's ``airframe.v_up / v_dn / v_lv``.  No networking here (see ``twin.emulator.link``).

Times are simulated seconds since 00:00 UTC of the scenario date; positions are ENU metres
about the scenario origin; ``alt`` is metres above the ground (flat ground at ``levels.ground``).
"""

from __future__ import annotations

from collections.abc import Sequence

from uav_twin.twin.emulator.autopilot import Autopilot
from uav_twin.twin.emulator.autopilot_mission import MissionExecutor
from uav_twin.twin.emulator.failsafe import Failsafe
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
from uav_twin.twin.emulator.motion import LEVEL_TOL_M, Motion
from uav_twin.twin.emulator.params import ParamTable
from uav_twin.twin.emulator.personality import Personality, personality
from uav_twin.twin.model import physics as ph
from uav_twin.twin.model.energy import Energy
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import Scenario

#: how long moves take: "ideal" (the paper's: distance / speed) or "autopilot" (plus what the
#: personality's autopilot takes: spin-up, settling, the start of a landing; ``Timing``)
TIMINGS = ("ideal", "autopilot")


class Vehicle(Motion, Energy, Failsafe, Autopilot, MissionExecutor):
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
        self.armed = False
        self.mode = self.p.boot_mode
        self._init_battery(initial_wh)
        self._init_faults()
        self.params = ParamTable(self.p, s, self.home[0])
        for name, value in dict(params).items():
            if name not in self.params:
                raise UavTwinError(f"params: {name} is not a {self.p.name} parameter of the twin")
            self.params.set(name, float(value))
        self._apply_params()
        self._init_autopilot()
        self._init_mission()
        #: events for the link: ('text', severity, str) | ('current',) | ('reached', seq) | ('battery',)
        self.outbox: list[tuple] = []
        self._init_motion()
        self._p_harv_t = -1.0
        self._p_harv = 0.0

    def _init_battery(self, initial_wh: float | None) -> None:
        """The battery at the start (Wh; default the scenario's ``battery.initial_wh``, at most full)."""
        s = self.s
        self.cap = float(s.battery.capacity_wh)
        self.initial_wh = float(s.battery.initial_wh if initial_wh is None else initial_wh)
        self.battery_wh = min(self.initial_wh, self.cap)
        self.failed = False  # battery ran empty
        self.used_wh = 0.0  # energy drawn from the battery
        self.harvested_wh = 0.0  # solar energy stored in the battery (after clipping)
        self.spilled_wh = 0.0  # solar energy lost because the battery was full
        self.deficit_wh = 0.0  # energy needed after the battery ran empty (failsafe landing)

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

    # ------------------------------------------------------------------ speeds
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
