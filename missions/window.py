"""The flown window of a plan: from A:00 (from the plan's state then) to B, when its vehicles must start
to be there in time, and the SITL speed-ups this machine sustains."""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from uav_twin.missions.config import BRINGUP_WALL_S
from uav_twin.missions.items import uav_legs
from uav_twin.missions.plan import Plan
from uav_twin.missions.summary import day_epoch_ns
from uav_twin.twin.model import physics
from uav_twin.twin.model.errors import UavTwinError

if TYPE_CHECKING:
    from uav_twin.missions.config import RunConfig

#: SITL speed-up by autopilot (simulated s per wall s): at most (``[0]``), and what two idle cores
#: sustain for the whole fleet (``[1]``: speed-up x vehicles), using ``FLEET_CORES`` of them.
#: ArduCopter runs in lockstep up to about 50x at two thirds of a core; PX4 SIH takes a core at 10x (9x
#: achieved), and a PX4 starved of CPU stops answering its parameter protocol and times its own sensors
#: out (SIH is not in lockstep), so a fleet shares about 1.4 cores.
SITL_SPEED = {"ardupilot": (50.0, 115.0), "px4": (10.0, 14.0)}
FLEET_CORES = {"ardupilot": 1.5, "px4": 1.4}
MIN_SITL_SPEED = 1.0  # the default never asks a SITL build to run slower than real time
EXECUTOR_TASKS = 1.0  # the executor's own share: it runs beside the fleet all day


def sitl_speed(autopilot: str, n: int, others: float | None = None) -> float:
    """The default SITL speed-up for ``n`` vehicles of ``autopilot`` on this host: the fleet's sustained
    speed-up scaled by the share of ``FLEET_CORES`` the fleet gets beside the executor and ``others``
    tasks runnable now (the kernel shares the cores out evenly; measured by :func:`runnable_others`
    when None)."""
    top, fleet = SITL_SPEED[autopilot]
    n = max(1, n)
    busy = EXECUTOR_TASKS + (runnable_others() if others is None else max(0.0, others))
    cores = min(FLEET_CORES[autopilot], (os.cpu_count() or 1) * n / (n + busy))
    return round(max(MIN_SITL_SPEED, min(top, fleet * cores / FLEET_CORES[autopilot] / n)), 1)


def runnable_others(samples: int = 10, every_s: float = 0.03) -> float:
    """Tasks runnable on this host besides the caller: the mean of ``/proc/stat``'s ``procs_running``
    over ``samples`` reads ``every_s`` s apart, less the reading thread; 0.0 where it cannot be read."""
    seen = []
    for k in range(samples):
        try:
            with open("/proc/stat", "rb") as f:
                line = next(ln for ln in f if ln.startswith(b"procs_running"))
        except (OSError, StopIteration):
            return 0.0
        seen.append(int(line.split()[1]))
        if k + 1 < samples:
            time.sleep(every_s)
    return max(0.0, sum(seen) / len(seen) - 1.0)


CONNECT_SPEED = 100.0  # the speed assumed of --connect vehicles for the bring-up's allowance
MARGIN_S = 60.0  # simulated s between a window's first moves being done and its first hour
BRINGUP_SIM_S = 60.0  # simulated s a vehicle needs to be ready (ArduCopter: its EKF uses GPS at ~42 s)


@dataclass(frozen=True)
class Window:
    """The flown part of the plan: from ``first_hour``:00 (from the plan's state then) to ``end_s``.

    The missions start at ``start_s`` (simulated s since 00:00; before ``first_hour``:00 by the time
    the UAVs need to reach their state then, ``prelude_s``, a margin and the bring-up's lead).
    ``epoch_ns``: unix time of the plan's 00:00; ``start_wh``: each UAV's battery at ``start_s``, Wh;
    ``twin_wh``: what the embedded twin is given (None: the scenario's own); ``sitl_speed``: the
    speed-up asked of SITL vehicles (``--sitl-speed``, else :func:`sitl_speed` measured once here;
    None without SITL)."""

    first_hour: int
    end_s: float
    start_s: float
    prelude_s: float
    epoch_ns: int
    start_wh: tuple[float, ...]
    twin_wh: tuple[float, ...] | None
    sitl_speed: float | None = None

    @property
    def last_hour(self) -> int:
        """The hour after the last one flown (an hour cut short counts)."""
        return math.ceil(self.end_s / 3600.0)

    @property
    def hours(self) -> range:
        """The hours flown, whole or in part."""
        return range(self.first_hour, self.last_hour)

    @property
    def latest_s(self) -> float:
        """The latest a UTC vehicle clock on the plan's day may be (s since 00:00) and still leave the
        window its time: the window's first moves done, with the margin, by ``first_hour``:00."""
        return self.first_hour * 3600.0 - self.prelude_s - MARGIN_S

    def late(self, plan_s: float) -> bool:
        """Does a vehicle whose clock reads ``plan_s`` (s since 00:00) start its first moves late?"""
        return bool(self.first_hour) and plan_s + self.prelude_s > self.first_hour * 3600.0 - MARGIN_S / 2


def flown_window(plan: Plan, cfg: RunConfig) -> Window:
    """The window ``cfg`` asks of ``plan`` (one line if it does not fit), with when its vehicles start
    and their batteries then."""
    first_hour, end_s = check_window(plan, cfg.first_hour, cfg.end_s)
    pre = prelude_s(plan, first_hour)
    sc = cfg.sitl
    speed = sc.speed or (sitl_speed(sc.autopilot, plan.n_uavs) if sc.autopilot else None)
    start_s = window_start_s(plan, first_hour, sc.autopilot, speed, sc.bringup_wall_s, prelude=pre)
    twin = twin_batteries(plan, first_hour, start_s)
    start = twin if twin is not None else plan.start_batteries()
    return Window(
        first_hour=first_hour,
        end_s=end_s,
        start_s=start_s,
        prelude_s=pre,
        epoch_ns=day_epoch_ns(plan),
        start_wh=tuple(start),
        twin_wh=None if twin is None else tuple(twin),
        sitl_speed=speed,
    )


def check_window(plan: Plan, first_hour: int, end_s: float | None) -> tuple[int, float]:
    """The window (first hour, end s) checked against the plan; one line if it does not fit."""
    T = plan.n_hours
    a, end = int(first_hour), float(T * 3600.0 if end_s is None else end_s)
    if not 0 <= a < T or not a * 3600.0 < end <= T * 3600.0:
        raise UavTwinError(
            f"--hours {a}-{end / 3600:g}: the plan has hours 0-{T}; give A-B with 0 <= A < B <= {T}"
        )
    return a, end


def prelude_s(plan: Plan, first_hour: int) -> float:
    """Simulated s the slowest UAV needs to reach its state at ``first_hour``:00 from its home."""
    if first_hour == 0:
        return 0.0
    done = [
        max(
            (leg.expect_s for leg in uav_legs(plan, i, first_hour, start_s=0.0) if leg.hour < first_hour),
            default=0.0,
        )
        for i in range(plan.n_uavs)
    ]
    return max(done)


def twin_batteries(plan: Plan, first_hour: int, start_s: float) -> list[float] | None:
    """The embedded twin's batteries at ``start_s`` for a window from ``first_hour``: the plan's at
    first_hour:00 plus what each UAV spends (by the paper's model) reaching its state then and holding
    it until the hour, less what a UAV at the charging level harvests meanwhile, so that it is at the
    plan's battery at first_hour:00 (for a day from 00:00: the plan's start batteries; None where those
    are the scenario's)."""
    if first_hour == 0:
        return None if plan.initial_battery_wh is None else plan.start_batteries()
    s = plan.scenario
    pred = plan.evaluate().battery_end_wh[first_hour - 1]
    out = []
    for i in range(plan.n_uavs):
        e = float(pred[i])
        moves = [g for g in uav_legs(plan, i, first_hour, start_s=start_s) if g.hour < first_hour]
        if moves:
            lv = moves[-1].action
            arrive = moves[-1].expect_s
            e += float(physics.transit_energy(s, physics.GROUND, lv))
            e += float(physics.hover_power(s)) * max(0.0, first_hour * 3600.0 - arrive) / 3600.0
            if lv == physics.CHARGE and arrive < first_hour * 3600.0:
                e -= float(physics.harvest_energy(s, arrive / 3600.0, float(first_hour)))
            if len(moves) > 1:  # the level leg to its serving position
                e += float(physics.level_flight_power(s)) * (moves[1].expect_s - moves[0].expect_s) / 3600.0
        out.append(min(e, float(s.battery.capacity_wh)))
    return out


def window_start_s(
    plan: Plan,
    first_hour: int,
    sitl: str | None = None,
    speed: float | None = None,
    bringup_wall_s: float = BRINGUP_WALL_S,
    prelude: float | None = None,
) -> float:
    """When the flown window's vehicles start (simulated s since 00:00): at once for a day flown from
    00:00 (the embedded twin waits, paused); for a later window, early enough that every UAV is in its
    state at first_hour:00, after a margin and the bring-up (``bringup_wall_s`` wall s at the vehicles'
    speed: ``sitl``'s, else that assumed of --connect vehicles); ``prelude``: :func:`prelude_s` when
    known."""
    if first_hour == 0:
        return 0.0
    speed = speed or (sitl_speed(sitl, plan.n_uavs) if sitl else CONNECT_SPEED)
    lead = MARGIN_S + BRINGUP_SIM_S + bringup_wall_s * speed
    pre = prelude_s(plan, first_hour) if prelude is None else prelude
    return first_hour * 3600.0 - pre - lead


def parse_hours(spec: str, n_hours: int) -> tuple[int, float]:
    """``A-B`` (``B`` as H or H:MM) -> (first hour, end in simulated s since 00:00); one line if bad."""
    a, sep, b = spec.partition("-")
    try:
        first = int(a)
        h, _, m = b.partition(":")
        end_s = int(h) * 3600.0 + (int(m) * 60.0 if m else 0.0)
        if m and not 0 <= int(m) < 60:
            raise ValueError
    except ValueError:
        raise UavTwinError(
            f"--hours {spec!r}: expected A-B, e.g. 5-8 or 5-5:20 (hours of the plan)"
        ) from None
    if not sep or not 0 <= first < n_hours or not first * 3600.0 < end_s <= n_hours * 3600.0:
        raise UavTwinError(
            f"--hours {spec!r}: the plan has hours 0-{n_hours}; give A-B with 0 <= A < B <= {n_hours}"
        )
    return first, end_s
