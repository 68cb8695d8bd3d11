"""Conformance in flight, ArduPilot (ArduCopter): the start sequence (MISSION_START with items
DENIED, no arming in AUTO, GUIDED + arm + MISSION_START), the final NAV_LAND (no REACHED, disarm,
mission back to item 1), DISARM_DELAY on the ground (disarm, mission restarts), a landing inside the
mission (goes on only with DISARM_DELAY 0 and MIS_OPTIONS 4 and a NAV_TAKEOFF next), the time-of-day
NAV_DELAY (the vehicle's UTC; a time passed waits for the next day) and the airborne NAV_DELAY (holds).
Times are simulated seconds, compared within :func:`conftest.tolerance`."""

from __future__ import annotations

import datetime as dt

import pytest
from flights import ap_speeds, flight, fly, north, same_times
from station import Item, M, Station

pytestmark = pytest.mark.sitl  # flies a SITL build: run apart from the rest (tests/conftest.py)

AP = "ardupilot"
GUIDED, AUTO = 4, 3
INT8, INT16 = M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_INT16
MISSION = M.MAV_FRAME_MISSION
DAY = (("DISARM_DELAY", 0.0, INT8), ("MIS_OPTIONS", 4.0, INT16))  # what a day with landings needs


def _both(script) -> dict:
    return {k: fly(AP, k, script) for k in ("twin", "sitl")}


def _mode(gs: Station) -> tuple[int, bool]:
    """(custom_mode, armed) of the newest HEARTBEAT after a short while."""
    gs.wait_sim(3.0)
    return gs.hb.custom_mode, gs.armed


def _guided_arm_start(gs: Station) -> tuple:
    """GUIDED, arm, MISSION_START(0, 0): their results, and the simulated time of the start."""
    res = gs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)
    arm = gs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    t0 = gs.sim
    return (res, arm, gs.command(M.MAV_CMD_MISSION_START, 0, 0)), t0


def _fly_until_disarmed(gs: Station, t0: float, sim_s: float) -> None:
    gs.until(lambda: gs.armed, 20.0)
    gs.until(lambda: not gs.armed, t0 + sim_s - gs.sim)
    gs.wait_sim(3.0)


def _here_items(gs: Station, *cmds: tuple) -> list[Item]:
    """seq 0 (the home slot) and the items ``(command, z, p1)`` at the vehicle's position."""
    h = north(gs)
    items = [Item(M.MAV_CMD_NAV_WAYPOINT, x=h[0], y=h[1])]
    for cmd, z, p1 in cmds:
        frame = MISSION if cmd == M.MAV_CMD_NAV_DELAY else M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        pos = (0, 0) if cmd == M.MAV_CMD_NAV_DELAY else h
        hms = (-1.0, -1.0, -1.0) if cmd == M.MAV_CMD_NAV_DELAY else (0.0, 0.0, 0.0)
        items.append(Item(cmd, frame, p1, *hms, x=pos[0], y=pos[1], z=z))
    return items


TK, LAND, DELAY = M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_DELAY


def _from_first(events: list[tuple[float, int]]) -> list[tuple[float, int]]:
    """``events`` timed from the first of them."""
    return [(t - events[0][0], q) for t, q in events] if events else []


def test_start_sequence_and_final_land() -> None:
    def script(gs: Station) -> dict:
        ap_speeds(gs)
        assert gs.upload(_here_items(gs, (TK, 5.0, 0.0), (LAND, 0.0, 0.0)))[0] == M.MAV_MISSION_ACCEPTED
        out = {"start 1 2": gs.command(M.MAV_CMD_MISSION_START, 1, 2)}
        out["start disarmed"] = (gs.command(M.MAV_CMD_MISSION_START, 0, 0), _mode(gs))
        out["arm in AUTO"] = (gs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1), _mode(gs))
        out["guided arm start"], t0 = _guided_arm_start(gs)
        _fly_until_disarmed(gs, t0, 60.0)
        out["flying"] = (AUTO, True) in [(c, a) for t, c, a in gs.obs.modes if t >= t0 - 1.0]
        return {**out, **flight(gs, t0), "end": gs.cur[:3]}

    out = _both(script)
    tw, si = out["twin"], out["sitl"]
    for key in ("start 1 2", "start disarmed", "arm in AUTO", "guided arm start", "flying"):
        assert tw[key] == si[key], (key, tw[key], si[key])
    assert si["start 1 2"] == M.MAV_RESULT_DENIED and si["start disarmed"] == (0, (AUTO, False))
    assert si["arm in AUTO"][0] == M.MAV_RESULT_FAILED and si["flying"]
    same_times(tw["reached"], si["reached"], "MISSION_ITEM_REACHED")
    same_times(tw["arming"], si["arming"], "armed / disarmed (from the last reached)", legs=False)
    assert [q for _t, q in si["reached"]] == [1]  # no MISSION_ITEM_REACHED for the final NAV_LAND
    assert tw["end"][0] == si["end"][0] == 1  # the mission is back at item 1


def test_disarm_delay_on_the_ground_restarts_the_mission() -> None:
    def script(gs: Station) -> dict:
        assert gs.set_param("DISARM_DELAY", 4.0, INT8)[0].param_value == 4.0
        gs.upload(_here_items(gs, (DELAY, 0.0, 20.0), (TK, 5.0, 0.0), (LAND, 0.0, 0.0)))
        _res, t0 = _guided_arm_start(gs)
        gs.until(lambda: gs.armed, 20.0)
        gs.until(lambda: not gs.armed, 60.0)
        gs.until(lambda: gs.cur[0] == 2, t0 + 60.0 - gs.sim)
        gs.wait_sim(3.0)
        f = flight(gs, t0)
        t_off = next((t for t, a in f["armed"] if not a), float("nan"))  # the HEARTBEAT that said so
        top = max((a for t, a in gs.obs.alts if t >= t0), default=0.0)
        return {**f, "t_off": t_off, "top": top, "end": gs.cur[:3]}

    out = _both(script)
    tw, si = out["twin"], out["sitl"]
    same_times(tw["arming"], si["arming"], "armed / disarmed", legs=False)
    for o in (tw, si):
        t_reached = {q: t for t, q in o["reached"]}[1]
        assert abs(t_reached - (o["t_off"] + 20.0)) < 1.5, o  # the delay began again at the disarm
        assert o["end"][0] == 2 and o["top"] < 1.0 and o["arming"][-1][1] is False  # no take-off
    # each t_off is the first HEARTBEAT after the disarm (1 Hz of simulated time): up to 1 s late on
    # either side, and a busy host adds to when the station reads it
    assert abs(tw["t_off"] - si["t_off"]) < 2.0


def test_landing_inside_the_mission_goes_on_only_with_the_day_params() -> None:
    def script(gs: Station) -> dict:
        ap_speeds(gs, DAY)
        items = _here_items(
            gs, (TK, 5.0, 0.0), (LAND, 0.0, 0.0), (DELAY, 0.0, 3.0), (TK, 5.0, 0.0), (LAND, 0.0, 0.0)
        )
        gs.upload(items)
        _res, t0 = _guided_arm_start(gs)
        _fly_until_disarmed(gs, t0, 90.0)
        day = {**flight(gs, t0), "end": gs.cur[:3]}
        gs.set_param("MIS_OPTIONS", 0.0, INT16)  # without ContinueAfterLand: the first landing ends it
        _res, t1 = _guided_arm_start(gs)
        _fly_until_disarmed(gs, t1, 60.0)
        return {"day": day, "no continue": {**flight(gs, t1), "end": gs.cur[:3]}}

    out = _both(script)
    for case, reached in (("day", [1, 2, 3, 4]), ("no continue", [1])):
        tw, si = out["twin"][case], out["sitl"][case]
        same_times(tw["reached"], si["reached"], f"{case}: MISSION_ITEM_REACHED")
        same_times(tw["arming"], si["arming"], f"{case}: armed / disarmed", legs=False)
        assert [q for _t, q in si["reached"]] == reached and [a for _t, a in si["arming"]] == [True, False]
        assert tw["end"][0] == si["end"][0] == 1


def test_time_of_day_delay_and_airborne_delay() -> None:
    def script(gs: Station) -> dict:
        ap_speeds(gs, DAY)
        off = gs.state["utc_off"]
        lead = 25.0  # simulated s from the upload to item 1's time of day
        for _ in range(3):  # a busy host makes the upload and the start cost more of the vehicle's clock
            t_up = gs.sim
            now = dt.datetime.fromtimestamp(off + t_up, dt.UTC)
            target, passed = now + dt.timedelta(seconds=lead), now - dt.timedelta(seconds=60)
            items = _here_items(
                gs, (DELAY, 0.0, -1.0), (TK, 10.0, 0.0), (DELAY, 0.0, 4.0), (DELAY, 0.0, -1.0)
            )
            items += _here_items(gs, (LAND, 0.0, 0.0))[1:]
            for k, t in ((1, target), (4, passed)):
                items[k].p2, items[k].p3, items[k].p4 = t.hour, t.minute, t.second
            gs.upload(items)
            spent = gs.sim - t_up
            if 4.0 * spent + 10.0 <= lead:  # the start (a few commands) fits in what is left
                break
            lead = 8.0 * spent + 25.0
        _res, t0 = _guided_arm_start(gs)
        gs.until(lambda: gs.cur[0] == 4, 120.0)
        t4 = gs.sim
        gs.wait_sim(8.0)
        stuck = gs.cur[0] == 4
        gs.send(M.MAVLink_mission_set_current_message(gs.target, 1, 5))
        _fly_until_disarmed(gs, t0, 120.0)
        f = flight(gs, t0)
        r = {q: t0 + t for t, q in f["reached"]}
        said = [
            (t, int(x.split()[1]))
            for t, _sev, x in gs.obs.texts
            if t >= t0 - 1e-6 and x.startswith("Delaying")
        ]
        waits = [n for _t, n in said]
        alts = [a for t, a in gs.obs.alts if r[2] + 0.5 <= t <= r[3]]
        return {
            "at target": abs(off + r[1] - target.replace(microsecond=0).timestamp()),
            # N of the first "Delaying N sec" against the vehicle's UTC when it said so (on a busy host
            # the start's commands may cost seconds of the vehicle's clock before the item begins)
            "first wait": said[0][1] - (target.replace(microsecond=0).timestamp() - (off + said[0][0]))
            if said
            else None,
            "waits": waits,
            "stuck": stuck and t4 > 0,
            "hold": max(alts) - min(alts),
            **f,
        }

    out = _both(script)
    tw, si = out["twin"], out["sitl"]
    # item 1 waits for a time of day set before the upload (asserted below): the legs from its end
    same_times(_from_first(tw["reached"]), _from_first(si["reached"]), "MISSION_ITEM_REACHED")
    for o in (tw, si):
        assert o["at target"] < 1.5, o  # the wait ended at hh:mm:ss of the vehicle's UTC
        assert o["stuck"] and len(o["waits"]) >= 3 and o["waits"][-1] > 80_000, o  # passed: the next day
        assert o["hold"] < 1.0, o  # the airborne NAV_DELAY holds its altitude
        assert abs(o["first wait"]) <= 1.5, o  # "Delaying N sec": N from the start to the target


def test_hand_takeoff_climbs_above_home_and_rtl_lands() -> None:
    """A ground station's hand flight (MAVProxy: ``mode guided``, ``arm throttle``, ``takeoff 20``,
    ``mode rtl``): COMMAND_LONG NAV_TAKEOFF's param7 is metres above home; RTL lands at home."""

    def script(gs: Station) -> dict:
        out = {"guided": gs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)}
        out["arm"] = gs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        out["takeoff"] = gs.command(TK, 0, 0, 0, float("nan"), float("nan"), float("nan"), 20.0)
        gs.until(lambda: gs.state.get("relalt", 0.0) > 19.0, 60.0)
        gs.wait_sim(8.0)  # settled at its altitude
        out["top"] = gs.state.get("relalt", 0.0)
        out["rtl"] = gs.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        gs.until(lambda: gs.state.get("relalt", 99.0) < 0.3, 120.0)
        gs.wait_sim(3.0)
        out["end"] = gs.state.get("relalt", 99.0)
        return out

    out = _both(script)
    tw, si = out["twin"], out["sitl"]
    for key in ("guided", "arm", "takeoff", "rtl"):
        assert tw[key] == si[key] == M.MAV_RESULT_ACCEPTED, (key, tw[key], si[key])
    assert abs(si["top"] - 20.0) < 1.0 and abs(tw["top"] - si["top"]) < 1.0, (tw["top"], si["top"])
    assert si["end"] < 0.5 and tw["end"] < 0.5, (tw["end"], si["end"])
