"""Conformance on the ground (one twin and one SITL vehicle per autopilot for the whole module):
identity and modes, parameters, mission upload and read-back, NAV_DELAY frames, an invalid mission,
MISSION_SET_CURRENT."""

from __future__ import annotations

import struct

import pytest
from conftest import AUTOPILOTS
from station import NAN, REL, Item, M, Station

from uav_twin.missions.items import f32

pytestmark = pytest.mark.sitl  # flies a SITL build: run apart from the rest (tests/conftest.py)

KINDS = ("twin", "sitl")
PX4, AP = "px4", "ardupilot"
HB_S = 30.0  # simulated s a HEARTBEAT is waited for (1 Hz simulated on SITL, 2 Hz wall on the twin)


BOTH = pytest.mark.parametrize("ground", AUTOPILOTS, indirect=True)
PX4_ONLY = pytest.mark.parametrize("ground", [PX4], indirect=True)
AP_ONLY = pytest.mark.parametrize("ground", [AP], indirect=True)


def both(ground, script) -> dict[str, object]:
    """``script(station)`` on the twin, then on the SITL vehicle: {"twin": result, "sitl": result}."""
    return {k: script(ground[k]) for k in KINDS}


def _autopilot(ground) -> str:
    return PX4 if ground["sitl"].hb.autopilot == M.MAV_AUTOPILOT_PX4 else AP


def agree(out: dict[str, object]) -> object:
    assert out["twin"] == out["sitl"], f"twin {out['twin']}\n sitl {out['sitl']}"
    return out["sitl"]


def _prearm_healthy(gs: Station) -> bool:
    """SYS_STATUS reports the pre-arm checks healthy (within 10 simulated seconds)."""
    bit = M.MAV_SYS_STATUS_PREARM_CHECK
    return gs.recv("SYS_STATUS", 10.0, lambda m: m.onboard_control_sensors_health & bit) is not None


@BOTH
def test_identity_and_ready_state(ground) -> None:
    autopilot = _autopilot(ground)

    def script(gs: Station) -> tuple:
        hb = gs.recv("HEARTBEAT", HB_S, lambda m: m.type != M.MAV_TYPE_GCS)
        st = gs.state
        return (
            hb.autopilot, hb.type, hb.base_mode, hb.custom_mode, hb.system_status,
            st["fix"] >= 3, _prearm_healthy(gs), st["landed"], st["ekf"] & 0x33F,
        )  # fmt: skip

    got = agree(both(ground, script))
    assert got[0] == (M.MAV_AUTOPILOT_PX4 if autopilot == PX4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert got[4] == M.MAV_STATE_STANDBY and got[5] and got[6]


MODES = {  # DO_SET_MODE (param2, param3) on the ground, disarmed
    PX4: [(3, 0), (4, 3), (4, 6), (4, 3)],  # POSCTL, AUTO.LOITER, AUTO.LAND, AUTO.LOITER
    AP: [(4, 0), (5, 0), (17, 0), (99, 0), (0, 0)],  # GUIDED, LOITER, BRAKE, no such mode, STABILIZE
}


@BOTH
def test_modes_on_the_ground(ground) -> None:
    autopilot = _autopilot(ground)

    def script(gs: Station) -> list:
        out = []
        for p2, p3 in MODES[autopilot]:
            res = gs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, p2, p3, second_s=3.0)
            hb = gs.recv("HEARTBEAT", HB_S, lambda m: m.type != M.MAV_TYPE_GCS)
            hb = gs.recv("HEARTBEAT", HB_S, lambda m: m.type != M.MAV_TYPE_GCS) or hb
            out.append((res, hb.custom_mode, hb.base_mode))
        return out

    got = agree(both(ground, script))
    assert len({c for _ok, c, _b in got}) >= 2  # the mode did change


def _decode(pv, bytewise: bool) -> float:
    if pv.param_type != M.MAV_PARAM_TYPE_REAL32 and bytewise:
        return struct.unpack("<i", struct.pack("<f", pv.param_value))[0]
    return pv.param_value


def _int32(v: int) -> float:
    return struct.unpack("<f", struct.pack("<i", v))[0]


@PX4_ONLY
def test_px4_parameters_and_speed_clamp(ground) -> None:
    real = M.MAV_PARAM_TYPE_REAL32

    def script(gs: Station) -> dict:
        out = {}
        for name in (
            "COM_DISARM_PRFLT",
            "COM_DISARM_LAND",
            "NAV_DLL_ACT",
            "MIS_TAKEOFF_ALT",
            "MPC_LAND_ALT1",
        ):
            pv = gs.get_param(name)
            out[name] = (pv.param_type, _decode(pv, True))
        for name in (
            "MPC_Z_VEL_MAX_UP",
            "MPC_Z_V_AUTO_UP",
            "MPC_XY_CRUISE",
            "MPC_TKO_SPEED",
            "MPC_LAND_SPEED",
        ):
            out[name] = gs.get_param(name).param_type  # the values are the scenario's on the twin
        out["max"] = [pv.param_value for pv in gs.set_param("MPC_Z_VEL_MAX_UP", 3.0, real)]
        t0 = gs.sim
        echo = gs.set_param("MPC_Z_V_AUTO_UP", 4.0, real)
        out["echo"] = echo[0].param_value
        gs.wait_sim(5.0)
        out["after"] = gs.get_param("MPC_Z_V_AUTO_UP").param_value
        for _ in range(2):  # a busy host loses a datagram: the clamp, asked for again, says it again
            if any("constrained by max speed" in x for x in gs.texts_since(t0)):
                break
            gs.set_param("MPC_Z_V_AUTO_UP", 4.0, real)
            gs.wait_sim(5.0)
        out["text"] = any("constrained by max speed" in x for x in gs.texts_since(t0))
        out["int_as_int"] = [
            _decode(pv, True) for pv in gs.set_param("NAV_DLL_ACT", _int32(0), M.MAV_PARAM_TYPE_INT32)
        ]
        out["int_as_float"] = len(gs.set_param("NAV_DLL_ACT", 0.0, real, sim_s=6.0))
        out["unknown"] = len(gs.set_param("NO_SUCH_PARAM", 1.0, real, sim_s=6.0))
        return out

    got = agree(both(ground, script))
    assert got["echo"] == 4.0 and got["after"] == 3.0 and got["text"]
    assert got["COM_DISARM_PRFLT"] == (real, 10.0) and got["NAV_DLL_ACT"][0] == M.MAV_PARAM_TYPE_INT32


@AP_ONLY
def test_ardupilot_parameters_c_cast(ground) -> None:
    real = M.MAV_PARAM_TYPE_REAL32

    def script(gs: Station) -> dict:
        out = {}
        for name in ("DISARM_DELAY", "MIS_OPTIONS", "LAND_SPEED_HIGH", "LAND_ALT_LOW", "WPNAV_ACCEL_Z"):
            pv = gs.get_param(name)
            out[name] = (pv.param_type, pv.param_value, pv.param_index)
        for name in ("WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "LAND_SPEED"):
            out[name] = gs.get_param(name).param_type
        for value in (2.7, 300.0, -3.0, 10.0):
            pv = gs.set_param("DISARM_DELAY", value, real)
            out[f"dd {value}"] = [(v.param_type, v.param_value) for v in pv]
        out["up"] = [(v.param_type, v.param_value) for v in gs.set_param("WPNAV_SPEED_UP", 400.0, real)]
        gs.set_param("WPNAV_SPEED_UP", 250.0, real)
        out["unknown"] = len(gs.set_param("NO_SUCH_PARAM", 1.0, real, sim_s=6.0))
        out["unknown read"] = gs.get_param("NO_SUCH_PARAM", tries=1)
        return out

    got = agree(both(ground, script))
    assert got["DISARM_DELAY"] == (M.MAV_PARAM_TYPE_INT8, 10.0, 65535)
    assert got["dd 2.7"] == [(M.MAV_PARAM_TYPE_INT8, 2.0)] and got["dd 300.0"] == [
        (M.MAV_PARAM_TYPE_INT8, 127.0)
    ]


def _readback_items(autopilot: str, here: tuple[int, int]) -> list[Item]:
    lat, lon = here
    north = lat + 900  # about 10 m
    if autopilot == PX4:
        return [
            Item(M.MAV_CMD_NAV_TAKEOFF, REL, 0, 0, 0, NAN, 0, 0, 10.0),
            Item(
                M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, NAN, NAN, NAN, NAN, north, lon, 12.0
            ),
            Item(M.MAV_CMD_NAV_LOITER_TIME, REL, 10, NAN, NAN, NAN, north, lon, 12.0),
            Item(M.MAV_CMD_NAV_DELAY, M.MAV_FRAME_MISSION, 5, -1, -1, -1),
            Item(M.MAV_CMD_NAV_DELAY, M.MAV_FRAME_MISSION, -1, 12, 34, 56),
            Item(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL, 0, 0, 0, 0, lat, lon, 300.0),
            Item(M.MAV_CMD_NAV_LAND, REL, NAN, NAN, NAN, NAN, lat, lon, 0.0),
        ]
    return [
        Item(M.MAV_CMD_NAV_WAYPOINT, REL, 0, 0, 0, 0, north, lon, 50.0),  # seq 0: becomes the home
        Item(M.MAV_CMD_NAV_DELAY, M.MAV_FRAME_MISSION, -1, 5, 10, 0),
        Item(M.MAV_CMD_NAV_DELAY, REL, -1, 5, 11, 30),
        Item(M.MAV_CMD_NAV_DELAY, M.MAV_FRAME_GLOBAL, 15, -1, -1, -1),
        Item(M.MAV_CMD_NAV_TAKEOFF, REL, 0, 0, 0, NAN, 0, 0, 30.0),
        Item(M.MAV_CMD_NAV_WAYPOINT, REL, 0, 2.0, 0, NAN, north, lon, 40.0),
        Item(M.MAV_CMD_NAV_LOITER_TIME, REL, 20, 0, 5, 1, north, lon, 40.0),
        Item(M.MAV_CMD_NAV_LAND, REL, 0, 0, 0, NAN, 0, 0, 0.0),
    ]


def _item_key(it) -> tuple:
    return (it.seq, it.frame, it.command, it.autocontinue, it.mission_type)


@BOTH
def test_upload_and_read_back(ground) -> None:
    autopilot = _autopilot(ground)

    def script(gs: Station) -> dict:
        here = (gs.state["lat"], gs.state["lon"])
        items = _readback_items(autopilot, here)
        ack, asked = gs.upload(items)
        back = gs.readback()
        params = [[(p, getattr(it, f"param{p}")) for p in (1, 2, 3, 4)] for it in back]
        home = back[0]
        out = {
            "ack": ack,
            "asked": sorted(set(asked)),
            "count": len(back),
            "items": [_item_key(it) for it in back],
            "params": [[("nan" if v != v else v) for _p, v in ps] for ps in params],
            "xyz sent": [
                (it.x, it.y, f32(it.z)) == (i.x, i.y, f32(i.z)) for it, i in zip(back, items, strict=True)
            ],
            "home_cmd": (home.command, home.frame),
        }
        hp = gs.state["home"]
        out["home_at_home"] = abs(home.x - hp.latitude) < 20 and abs(home.y - hp.longitude) < 20
        out["home_amsl"] = abs(home.z - hp.altitude / 1000.0) < 1.0
        return out

    got = agree(both(ground, script))
    assert got["ack"] == M.MAV_MISSION_ACCEPTED and got["count"] == len(_readback_items(autopilot, (0, 0)))
    assert (got["home_cmd"] == (16, 0) and got["home_at_home"]) == (autopilot == AP)


@PX4_ONLY
def test_px4_nav_delay_frames(ground) -> None:
    def script(gs: Station) -> list:
        base = [Item(M.MAV_CMD_NAV_TAKEOFF, z=10.0), Item(M.MAV_CMD_NAV_LAND)]
        out = [gs.upload(base)[0]]
        for frame in (M.MAV_FRAME_MISSION, REL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL):
            items = [base[0], Item(M.MAV_CMD_NAV_DELAY, frame, 5, -1, -1, -1), base[1], base[1]]
            ack, asked = gs.upload(items)
            back = gs.readback()
            out.append((frame, ack, len(asked), [it.command for it in back]))
        return out

    got = agree(both(ground, script))
    assert got[1][1] == M.MAV_MISSION_ACCEPTED and got[2][1] == M.MAV_MISSION_UNSUPPORTED


@PX4_ONLY
def test_px4_second_takeoff_makes_the_mission_invalid(ground) -> None:
    def script(gs: Station) -> list:
        out = []
        for second in (M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_WAYPOINT):
            items = [
                Item(M.MAV_CMD_NAV_TAKEOFF, z=10.0),
                Item(M.MAV_CMD_NAV_LAND),
                Item(M.MAV_CMD_NAV_DELAY, M.MAV_FRAME_MISSION, 3, -1, -1, -1),
                Item(second, z=10.0),
                Item(M.MAV_CMD_NAV_LAND),
            ]
            ack, _ = gs.upload(items)
            gs.wait_sim(5.0)
            state = gs.cur[2]
            if second == M.MAV_CMD_NAV_TAKEOFF:
                t0 = gs.sim
                res = gs.command(M.MAV_CMD_MISSION_START, 0, len(items) - 1)
                text = gs.until(lambda t0=t0: any("No valid mission" in x for x in gs.texts_since(t0)), 20.0)
                out.append((ack, state, res, text, gs.armed))
            else:
                out.append((ack, state))
        return out

    got = agree(both(ground, script))
    assert got[0] == (M.MAV_MISSION_ACCEPTED, 1, M.MAV_RESULT_DENIED, True, False)
    assert got[1] == (M.MAV_MISSION_ACCEPTED, 2)


@BOTH
def test_mission_set_current(ground) -> None:
    autopilot = _autopilot(ground)

    def script(gs: Station) -> dict:
        items = [Item(M.MAV_CMD_NAV_TAKEOFF, z=10.0)] + [
            Item(M.MAV_CMD_NAV_WAYPOINT, z=10.0 + k) for k in range(3)
        ]
        items.append(Item(M.MAV_CMD_NAV_LAND))
        if autopilot == AP:
            items.insert(0, Item(M.MAV_CMD_NAV_WAYPOINT))
        gs.upload(items)
        gs.wait_sim(5.0)
        out = {}
        t0 = gs.sim
        gs.request(M.MAVLink_mission_set_current_message(gs.target, 1, 2))
        cur = gs.recv("MISSION_CURRENT", 10.0, lambda m: m.seq == 2, fresh=False)
        out["set 2"] = (cur is not None and cur.seq, cur is not None and cur.mission_state)
        gs.send(M.MAVLink_mission_set_current_message(gs.target, 1, 40))
        gs.wait_sim(5.0)
        out["set 40"] = (gs.cur[0], any("Not in list" in x for x in gs.texts_since(t0)))
        out["acks"] = [m.get_type() for m in gs.inbox if m.get_type() in ("MISSION_ACK", "COMMAND_ACK")]
        res = gs.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 3)
        gs.wait_sim(5.0)
        out["do 3"] = (res, gs.cur[0])
        return out

    got = agree(both(ground, script))
    assert got["set 2"][0] == 2 and got["set 40"][0] == 2
    assert got["do 3"] == ((M.MAV_RESULT_UNSUPPORTED, 2) if autopilot == PX4 else (M.MAV_RESULT_ACCEPTED, 3))
