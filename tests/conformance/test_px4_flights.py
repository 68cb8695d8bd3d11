"""Conformance in flight, PX4: MISSION_START arms, a final NAV_LAND disarms, a landing inside the
mission goes on (NAV_WAYPOINT takes off again), an airborne NAV_DELAY sinks where NAV_LOITER_TIME
holds, and a time-of-day NAV_DELAY completes at once.  Reach times are simulated seconds from the
MISSION_START, compared within :func:`conftest.tolerance`."""

from __future__ import annotations

import datetime as dt

import pytest
from conftest import tolerance
from flights import flight, fly, north, px4_speeds, px4_start, same_times, when
from station import Item, M, Station

pytestmark = pytest.mark.sitl  # flies a SITL build: run apart from the rest (tests/conftest.py)

PX4 = "px4"
LAND_SLACK_S = 5.0  # simulated s PX4 SITL's land detector may take beyond the tolerance (below)
MISSION = M.MAV_FRAME_MISSION


def _run(gs: Station, items: list[Item], sim_s: float) -> dict:
    """Upload, start, fly until disarmed after having been armed (or ``sim_s``)."""
    px4_speeds(gs)
    assert gs.upload(items)[0] == M.MAV_MISSION_ACCEPTED
    t0 = gs.sim
    res = px4_start(gs, len(items))
    gs.until(lambda: gs.armed, 30.0)
    mode = gs.hb.custom_mode
    gs.until(lambda: not gs.armed, t0 + sim_s - gs.sim)
    gs.wait_sim(2.0)
    return {"start": res, "mode": mode, "t0": t0, **flight(gs, t0), "end": gs.cur}


def same_arming(tw: dict, si: dict) -> None:
    """Armed (from the start) and disarmed (from the last MISSION_ITEM_REACHED) at the SITL's times,
    within the tolerance; the disarm may come up to LAND_SLACK_S later on PX4 SITL.  It disarmed
    0.0-0.9 simulated s after the final NAV_LAND was reached in 23 of 24 runs (idle, beside two and
    beside four CPU-bound loops) and after 8.7 s in one beside four, its land detector on the ground
    from the reach on (8.1 s once in a suite run on a busy host); the twin disarms after 1.8 s."""
    assert [a for _t, a in tw["arming"]] == [a for _t, a in si["arming"]], (tw["arming"], si["arming"])
    for (t_tw, a), (t_si, _a) in zip(tw["arming"], si["arming"], strict=True):
        slack = 0.0 if a else LAND_SLACK_S
        assert -tolerance(t_si) <= t_si - t_tw <= tolerance(t_si) + slack, (a, t_tw, t_si)


def _both(script) -> dict:
    return {k: fly(PX4, k, script) for k in ("twin", "sitl")}


def test_mission_start_arms_and_final_land_disarms() -> None:
    def script(gs: Station) -> dict:
        h, n = north(gs), north(gs, 10.0)
        items = [
            Item(M.MAV_CMD_NAV_TAKEOFF, x=h[0], y=h[1], z=5.0),
            Item(M.MAV_CMD_NAV_WAYPOINT, x=n[0], y=n[1], z=5.0),
        ]
        items.append(Item(M.MAV_CMD_NAV_LAND, x=n[0], y=n[1]))
        return _run(gs, items, 90.0)

    out = _both(script)
    tw, si = out["twin"], out["sitl"]
    assert (tw["start"], tw["mode"]) == (si["start"], si["mode"]) == (M.MAV_RESULT_ACCEPTED, 0x04040000)
    same_times(tw["reached"], si["reached"], "MISSION_ITEM_REACHED")
    same_arming(tw, si)
    assert [s for _t, s in si["reached"]] == [0, 1, 2] and [a for _t, a in si["armed"]] == [True, False]
    assert tw["end"][2] == si["end"][2] == 5  # mission complete


def test_landing_inside_the_mission_goes_on() -> None:
    def script(gs: Station) -> dict:
        h, n = north(gs), north(gs, 10.0)
        items = [
            Item(M.MAV_CMD_NAV_TAKEOFF, x=h[0], y=h[1], z=5.0),
            Item(M.MAV_CMD_NAV_LAND, x=h[0], y=h[1]),
            Item(M.MAV_CMD_NAV_DELAY, MISSION, 3, -1, -1, -1),
            Item(M.MAV_CMD_NAV_WAYPOINT, x=n[0], y=n[1], z=5.0),
            Item(M.MAV_CMD_NAV_LAND, x=n[0], y=n[1]),
        ]
        out = _run(gs, items, 150.0)
        t_land = when(out["reached"], 1) + out["t0"]
        out["delay_landed"] = landed_at(gs, t_land + 1.5)
        return out

    out = _both(script)
    tw, si = out["twin"], out["sitl"]
    assert [s for _t, s in si["reached"]] == [s for _t, s in tw["reached"]] == [0, 1, 2, 3, 4]
    # each leg within the tolerance; a landing (seq 1, 4) on PX4 SITL may take LAND_SLACK_S longer:
    # its land detector confirmed a 5 m landing after 8.2-9.7 simulated s in most runs and after
    # 13.3 s in two (on an idle host), where the twin's takes 8.9 s
    t_tw, t_si = [0.0] + [t for t, _s in tw["reached"]], [0.0] + [t for t, _s in si["reached"]]
    for k in range(1, len(t_si)):
        d_tw, d_si = t_tw[k] - t_tw[k - 1], t_si[k] - t_si[k - 1]
        slack = LAND_SLACK_S if k - 1 in (1, 4) else 0.0
        assert -tolerance(d_si) <= d_si - d_tw <= tolerance(d_si) + slack, (k - 1, d_tw, d_si)
    same_arming(tw, si)
    assert [a for _t, a in si["armed"]] == [True, False]
    assert tw["delay_landed"] == si["delay_landed"] == 1  # on the ground, armed, during the delay


def _airborne(gs: Station) -> dict:
    """TK 10 m, LOITER_TIME 4 s, NAV_DELAY to a time of day 2 min ahead, NAV_DELAY 4 s, WP, LAND."""
    utc = dt.datetime.fromtimestamp(gs.state["utc_us"] / 1e6, dt.UTC) + dt.timedelta(seconds=120)
    h, n = north(gs), north(gs, 10.0)
    items = [
        Item(M.MAV_CMD_NAV_TAKEOFF, x=h[0], y=h[1], z=10.0),
        Item(M.MAV_CMD_NAV_LOITER_TIME, p1=4.0, x=h[0], y=h[1], z=10.0),
        Item(M.MAV_CMD_NAV_DELAY, MISSION, -1, utc.hour, utc.minute, utc.second),
        Item(M.MAV_CMD_NAV_DELAY, MISSION, 4, -1, -1, -1),
        Item(M.MAV_CMD_NAV_WAYPOINT, x=n[0], y=n[1], z=10.0),
        Item(M.MAV_CMD_NAV_LAND, x=n[0], y=n[1]),
    ]
    out = _run(gs, items, 150.0)
    r = {q: t for t, q in out["reached"]}
    t0 = out["t0"]
    # seq 1 (ended by seq 2) ends at its item's altitude; PX4 SIH's reported altitude jumps by up to
    # 1.7 m between samples while it hovers, so each end is the median over its last second
    end_loiter = alt_median(gs, t0 + r[2] - 1.0, t0 + r[2])
    out["hold"] = end_loiter - items[1].z
    out["sink"] = end_loiter - alt_median(gs, t0 + r[3] - 1.0, t0 + r[3])
    return out


def test_airborne_delay_sinks_loiter_holds_time_of_day_at_once() -> None:
    out = _both(_airborne)
    tw, si = out["twin"], out["sitl"]
    # seq 1 ends where seq 2 (no wait) ends too: PX4 reports only seq 2 when both end in one cycle,
    # both when seq 2 ends a cycle later; the twin reports the last of the items done at one instant.
    # The legs after the airborne delay (seq 4, 5) follow where its sink left the vehicle, which
    # varies on PX4 (below): measured from the end of seq 3, PX4 SITL took 16.0-18.3 s to land in most
    # runs and 12.8 s in one; they are timed in test_mission_start_arms_and_final_land_disarms
    r_tw, r_si = ([(t, q) for t, q in o["reached"] if q != 1] for o in (tw, si))
    assert [q for _t, q in r_si] == [q for _t, q in r_tw] == [0, 2, 3, 4, 5]
    same_times(r_tw[:3], r_si[:3], "MISSION_ITEM_REACHED")
    for o in (tw, si):
        assert abs(o["hold"]) < 1.5, o["hold"]  # NAV_LOITER_TIME ends at its altitude
    # NAV_DELAY descends at up to about 1.5 m/s for its 4 s, where NAV_LOITER_TIME held within 1.5 m.
    # When PX4 SITL's descent begins within those 4 s varies from run to run, on an idle host and on a
    # busy one alike: it sank 1.3-3.9 m, or held (-0.4 m) when it began at their end; the twin
    # descends from their start
    assert 1.5 < tw["sink"] < 6.5, tw["sink"]
    assert -1.0 < si["sink"] < 6.5, si["sink"]
    r_tw, r_si = {q: t for t, q in tw["reached"]}, {q: t for t, q in si["reached"]}
    assert abs((r_tw[2] - r_tw[0]) - (r_si[2] - r_si[0])) < 2.0  # the time-of-day wait took no time


def landed_at(gs: Station, t: float) -> int | None:
    """The landed state last reported at or before simulated ``t``."""
    states = [v for s, v in gs.obs.landed if s <= t]
    return states[-1] if states else None


def alt_median(gs: Station, t_a: float, t_b: float) -> float:
    """The median relative altitude reported in simulated ``[t_a, t_b]`` (m)."""
    alts = sorted(a for s, a in gs.obs.alts if t_a <= s <= t_b)
    return alts[len(alts) // 2] if alts else float("nan")


def alt_at(gs: Station, t: float) -> float:
    """The relative altitude last reported at or before simulated ``t``."""
    alts = [a for s, a in gs.obs.alts if s <= t]
    return alts[-1] if alts else float("nan")
