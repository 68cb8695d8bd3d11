"""Bringing a fleet up before its day: which autopilot each vehicle is, until it may fly, the telemetry
the executor needs, the parameters the plan needs, and the start sequence, each as that vehicle's
dialect (:mod:`missions.dialects`) says.

Every step runs on all vehicles at once: a per-vehicle job is a generator of protocol transactions
(:mod:`missions.gcs`), :func:`run_jobs` drives them together and returns each job's one-line error.
"""

from __future__ import annotations

import math
import time
from collections.abc import Generator, Iterator
from typing import TYPE_CHECKING, Any

from uav_twin.missions import gcs
from uav_twin.missions.dialects import DEFAULT, Dialect, dialect_for
from uav_twin.missions.items import HOME, MissionItem
from uav_twin.twin.model.scenario import Scenario

if TYPE_CHECKING:
    from uav_twin.missions.tracking import VehicleState

M = gcs.mavlink
Job = Generator[Any, None, str | None]
#: the answers to a command that a vehicle may change its mind about (not UNSUPPORTED, not a timeout)
_REFUSED = (M.MAV_RESULT_DENIED, M.MAV_RESULT_FAILED, M.MAV_RESULT_TEMPORARILY_REJECTED)


def run_jobs(
    gs: gcs.GroundStation, jobs: dict[int, Iterator], deadline_s: float = 60.0
) -> dict[int, str | None]:
    """Run one job per link (``{link index: generator}``) together; ``{index: error or None}``.

    A job yields transactions (each runs to its end before the job goes on), or None to wait a poll
    (a pause); it returns its error line, or None."""
    out: dict[int, str | None] = {}
    cur: dict[int, Any] = {}
    end = time.monotonic() + deadline_s
    todo = dict(jobs)
    while todo:
        for i, job in list(todo.items()):
            tx = cur.get(i)
            if tx is not None and not tx.done:
                continue
            try:
                tx = next(job)
            except StopIteration as stop:
                out[i] = stop.value
                del todo[i]
                gs.transactions.pop(i, None)
                continue
            cur[i] = tx
            if tx is not None:
                gs.begin(tx)
        gs.poll(0.02)
        if time.monotonic() > end:
            for i in todo:
                out[i] = f"not done in {deadline_s:g} s"
                gs.transactions.pop(i, None)
            break
    return out


def pause(wall_s: float) -> Iterator[None]:
    """Yield None (a poll each) for ``wall_s`` wall seconds: a job's wait."""
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        yield None


def identify(gs: gcs.GroundStation, skip: set[int] | frozenset[int] = frozenset()) -> list[Dialect]:
    """Each vehicle's dialect from its HEARTBEAT.autopilot; one line for a vehicle uav-twin cannot fly.
    The vehicles in ``skip`` (never heard) get the default dialect, unused."""
    return [
        DEFAULT
        if lk.index in skip
        else dialect_for(lk.autopilot, f"vehicle {lk.index} (udp {lk.host}:{lk.port})")
        for lk in gs.links
    ]


def not_ready(dialect: Dialect, state: dict[str, Any]) -> str:
    """Why a vehicle may not fly yet, from its latest telemetry (for the timeout's line)."""
    bits = [f"system status {state.get('system_status', '?')}"]
    if "ekf_flags" in state:
        bits.append(f"EKF flags 0x{state['ekf_flags']:x}")
    bits.append(f"GPS fix {state.get('fix', 'none')}")
    bits.append("home " + ("known" if state.get("home") else "not yet"))
    return ", ".join(bits)


#: wall s between asks for a home, the GPS fix and the clock while a vehicle is not ready (a lossy
#: link loses requests and answers alike)
ASK_AGAIN_S = 5.0


def wait_ready(
    gs: gcs.GroundStation, states: list[VehicleState], failed: dict[int, str], timeout_s: float
) -> dict[int, str]:
    """Poll until every vehicle's dialect says it may fly, for at most ``timeout_s``; returns the
    vehicles still not ready then, each with what it lacks (the caller leaves them on the ground)."""
    end = time.monotonic() + timeout_s
    next_ask = 0.0
    while True:
        waiting = [st.index for st in states if st.index not in failed and not st.dialect.ready(st.readiness)]
        if not waiting:
            return {}
        now = time.monotonic()
        if now > end:
            lacks = {i: not_ready(states[i].dialect, states[i].readiness) for i in waiting}
            return {
                i: f"not ready to fly after {timeout_s:g} s: {why} (is its simulator running?)"
                for i, why in lacks.items()
            }
        if now >= next_ask:  # a vehicle that streams nothing yet, or whose answers were lost
            next_ask = now + ASK_AGAIN_S
            run_jobs(gs, {i: _ask_home(gs.links[i]) for i in waiting}, deadline_s=10.0)
            continue
        gs.poll(0.05)


def _ask_home(lk: gcs.Link) -> Job:
    for msgid in (M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_SYSTEM_TIME):
        yield gcs.Command(link=lk, command=M.MAV_CMD_REQUEST_MESSAGE, params=(float(msgid),), retries=1)
    return None


def send_command(lk: gcs.Link, command: int, *params: float) -> None:
    """A COMMAND_LONG sent once, its ack not waited for (best effort)."""
    p = (tuple(params) + (0.0,) * 7)[:7]
    lk.send(M.MAVLink_command_long_message(lk.sysid, lk.compid, command, 0, *p))


def stream_job(lk: gcs.Link, dialect: Dialect, ready: bool = False) -> Job:
    """Ask for the telemetry the executor needs and turn the rest down (SET_MESSAGE_INTERVAL; with
    ``ready``, only what tells when the vehicle may fly).  Best effort, all at once: every request is
    sent twice without waiting for its ack (a vehicle that floods its link loses some of them, and a
    message it cannot stream is simply left as it is)."""
    table = dialect.ready_streams if ready else dialect.streams
    for _ in range(2):
        for msgid, hz in table:
            interval_us = 1e6 / hz if hz > 0 else -1.0
            cmd = M.MAV_CMD_SET_MESSAGE_INTERVAL
            lk.send(
                M.MAVLink_command_long_message(
                    lk.sysid, lk.compid, cmd, 0, float(msgid), interval_us, 0, 0, 0, 0, 0
                )
            )
        yield from pause(0.3)
    return None


def own_battery(
    gs: gcs.GroundStation, states: list[VehicleState], failed: dict[int, str], wall_s: float = 1.0
) -> list[bool]:
    """Which vehicles report their battery energy (the twin's NAMED_VALUE_FLOAT BATT_WH); the others
    get the executor's energy shadow."""
    for lk in gs.links:
        send_command(lk, M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT))
    end = time.monotonic() + wall_s
    while time.monotonic() < end and any(
        math.isnan(st.battery_wh) for st in states if st.index not in failed
    ):
        gs.poll(0.05)
    return [not math.isnan(st.battery_wh) for st in states]


def param_job(lk: gcs.Link, dialect: Dialect, scenario: Scenario, record: list) -> Job:
    """Read the dialect's parameters, set in order those that differ, then read them back: each must
    hold what was set (an autopilot may clamp a value after echoing it; PX4 echoes nothing for a value
    it already holds, so those are not set).  ``record`` gets (name, asked, read) for every one."""
    ps = dialect.params(scenario)
    held: dict[str, float] = {}
    for p in ps:
        rd = gcs.ParamRead(link=lk, name=p.name, bytewise=dialect.param_bytewise)
        yield rd
        if rd.error:
            return f"{dialect.name} parameter {p.name}: {rd.error}"
        held[p.name] = rd.value
    todo = [p for p in ps if not _same(held[p.name], p.value)]
    for p in todo:
        tx = gcs.ParamSet(link=lk, name=p.name, want=p.value, ptype=p.ptype, bytewise=dialect.param_bytewise)
        yield tx
        if tx.error:
            return f"{dialect.name} parameter {p.name}: {tx.error}"
    if todo:
        yield from pause(0.3)  # an autopilot applies its limits a moment after the echo (PX4)
    for p in todo:
        rd = gcs.ParamRead(link=lk, name=p.name, bytewise=dialect.param_bytewise)
        yield rd
        if rd.error:
            return f"{dialect.name} parameter {p.name}: {rd.error}"
        held[p.name] = rd.value
    for p in ps:
        record.append((p.name, p.value, held[p.name]))
        if not _same(held[p.name], p.value):
            return (
                f"{dialect.name} parameter {p.name} reads {held[p.name]:g} after setting {p.value:g} "
                "(the vehicle limits it: see docs/autopilots.md)"
            )
    return None


def _same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-5, abs_tol=1e-4)


def start_job(
    lk: gcs.Link, dialect: Dialect, items: list[MissionItem], first: int, retry_s: float = 5.0
) -> Job:
    """Start the mission at item ``first``: arm first where MISSION_START does not (ArduPilot, in the
    dialect's arm mode), make ``first`` the current item where MISSION_START starts from it.  Both
    are asked again, for ``retry_s`` wall s, while the vehicle refuses them: ArduCopter fails an arm
    while a pre-arm check has not passed yet ("Arm: Logging not started" on a busy host), PX4 denies
    MISSION_START for a moment after an upload.  An unanswered command is not asked again here."""
    if not items:
        return None
    if dialect.arm_first:
        if dialect.arm_mode is not None:
            mode = gcs.Command(link=lk, command=M.MAV_CMD_DO_SET_MODE, params=dialect.arm_mode)
            yield mode
            if mode.error:
                return f"set mode to arm: {mode.error}"
        arm = yield from _while_refused(lk, M.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), retry_s, 0.5)
        if arm.error:
            return f"arm: {arm.error}"
    if not dialect.start_last_item:  # MISSION_START(0, 0) starts from the current item
        lk.send(M.MAVLink_mission_set_current_message(lk.sysid, lk.compid, first))
        yield from pause(0.2)
    last = float(len(items) - 1) if dialect.start_last_item else 0.0
    params = (float(first) if dialect.start_last_item else 0.0, last)
    c = yield from _while_refused(lk, M.MAV_CMD_MISSION_START, params, retry_s, 0.2)
    return f"MISSION_START: {c.error}" if c.error else None


def _while_refused(
    lk: gcs.Link, command: int, params: tuple[float, ...], retry_s: float, every_s: float
) -> Generator[Any, None, gcs.Command]:
    """``command`` sent, and sent again every ``every_s`` wall s for ``retry_s`` while the vehicle
    answers it with a refusal (DENIED, FAILED, TEMPORARILY_REJECTED); the last try."""
    end = time.monotonic() + retry_s
    while True:
        c = gcs.Command(link=lk, command=command, params=params)
        yield c
        if not c.error or c.result not in _REFUSED or time.monotonic() > end:
            return c
        yield from pause(every_s)


def restart_job(lk: gcs.Link, dialect: Dialect, items: list[MissionItem], first: int, in_auto: bool) -> Job:
    """Fly a mission just uploaded to a vehicle that is under way, from item ``first``: MISSION_START
    with the first item where the autopilot takes one (PX4, the twin); else make it the current item
    (ArduPilot keeps flying AUTO from its current item) and MISSION_START if it is not in AUTO."""
    if dialect.start_last_item:
        c = gcs.Command(
            link=lk, command=M.MAV_CMD_MISSION_START, params=(float(first), float(len(items) - 1))
        )
        yield c
        return f"MISSION_START: {c.error}" if c.error else None
    lk.send(M.MAVLink_mission_set_current_message(lk.sysid, lk.compid, first))
    yield from pause(0.2)
    if in_auto:
        return None
    c = gcs.Command(link=lk, command=M.MAV_CMD_MISSION_START, params=(0.0, 0.0))
    yield c
    return f"MISSION_START: {c.error}" if c.error else None


def first_item(dialect: Dialect, items: list[MissionItem]) -> int:
    """The seq a mission starts from (after the home slot)."""
    return next((it.seq for it in items if it.kind != HOME), 0)
