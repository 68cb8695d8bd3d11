"""Conformance of what a ground station meets beyond the executor's needs (one twin and one SITL vehicle
per autopilot for the whole module): AUTOPILOT_VERSION capabilities, a read of a parameter that does
not exist, NAV_TAKEOFF while disarmed, the mission protocol's corner cases (an upload of count 0,
MISSION_CLEAR_ALL, an item out of sequence, an upload abandoned half way: who gives up, after how
long on the vehicle's clock, with what), MISSION_CURRENT after an upload, fence and rally items, the
parameter file by MAVLink FTP, PX4 armed in AUTO.TAKEOFF, and MISSION_START on the ground from an
item other than 0 (last: PX4 flies).

The twin runs at :data:`TWIN_SPEED_HERE`: its mission timers never give up sooner than a wall
second (``twin.emulator.link.mission``), which is under the autopilots' timeouts only at a low speed.
Every time compared is simulated seconds on the vehicle's clock."""

from __future__ import annotations

import contextlib
import itertools
import struct
from collections.abc import Iterator
from typing import Any

import pytest
from conftest import AUTOPILOTS, sitl_build, tolerance, vehicle
from station import NAN, REL, Item, M, Station

pytestmark = pytest.mark.sitl  # flies a SITL build: run apart from the rest (tests/conftest.py)

KINDS = ("twin", "sitl")
PX4, AP = "px4", "ardupilot"
TWIN_SPEED_HERE = 4.0
#: capabilities the real autopilots claim and the twin does not implement (docs/autopilots.md says why)
NOT_IMPLEMENTED = (
    M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_TERRAIN
    | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | M.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION
)
UPLOAD = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "STATUSTEXT")
GIVE_UP_S = 15.0  # simulated s an abandoned upload is watched (ArduPilot gives up after 8, PX4 after 5)
HOLD = {PX4: (4, 3), AP: (4, 0)}  # DO_SET_MODE param2, param3 of a hold mode (AUTO.LOITER, GUIDED)


@pytest.fixture(scope="module")
def answers(request: pytest.FixtureRequest) -> Iterator[dict[str, Station]]:
    """A twin (at :data:`TWIN_SPEED_HERE`) and a SITL vehicle of the autopilot ``request.param``."""
    autopilot = request.param
    sitl_build(autopilot)
    with contextlib.ExitStack() as stack:
        twin = stack.enter_context(vehicle("twin", autopilot, twin_speed=TWIN_SPEED_HERE))
        sitl = stack.enter_context(vehicle("sitl", autopilot))
        yield {"twin": twin, "sitl": sitl}


BOTH = pytest.mark.parametrize("answers", AUTOPILOTS, indirect=True)


def _autopilot(answers) -> str:
    return PX4 if answers["sitl"].hb.autopilot == M.MAV_AUTOPILOT_PX4 else AP


def agree(answers, script) -> Any:
    """``script(station, autopilot)`` on the twin, then on the SITL vehicle; both the same."""
    ap = _autopilot(answers)
    out = {k: script(answers[k], ap) for k in KINDS}
    assert out["twin"] == out["sitl"], f"twin {out['twin']}\n sitl {out['sitl']}"
    return out["sitl"]


def collect(gs: Station, types: tuple[str, ...], sim_s: float) -> list[tuple[float, Any]]:
    """Every message of ``types`` within ``sim_s`` simulated seconds from now: (simulated s, msg)."""
    out: list[tuple[float, Any]] = []

    def take() -> bool:
        out.extend((gs.sim, m) for m in gs.inbox if m.get_type() in types)
        gs.inbox.clear()
        return False

    gs.until(take, sim_s)
    take()
    return out


def count(gs: Station, mission_type: int = 0) -> int | None:
    """MISSION_COUNT of ``mission_type`` (the read ended with a MISSION_ACK, as a ground station does:
    PX4 stays busy until it comes)."""
    c = gs._ask(M.MAVLink_mission_request_list_message(gs.target, 1, mission_type), "MISSION_COUNT")
    gs.send(M.MAVLink_mission_ack_message(gs.target, 1, 0, mission_type))
    return None if c is None else c.count


def _items(gs: Station, autopilot: str) -> list[Item]:
    lat, lon = gs.state["lat"], gs.state["lon"]
    out = [
        Item(M.MAV_CMD_NAV_TAKEOFF, REL, 0, 0, 0, NAN, lat, lon, 10.0),
        Item(M.MAV_CMD_NAV_WAYPOINT, REL, 0, 0, 0, NAN, lat + 900, lon, 10.0),
        Item(M.MAV_CMD_NAV_LAND, REL, 0, 0, 0, NAN, lat, lon, 0.0),
    ]
    return [Item(M.MAV_CMD_NAV_WAYPOINT, REL, x=lat, y=lon), *out] if autopilot == AP else out


def _send_item(gs: Station, seq: int, it: Item, mission_type: int = 0) -> None:
    gs.send(
        M.MAVLink_mission_item_int_message(
            gs.target, 1, seq, it.frame, it.command, 0, 1, it.p1, it.p2, it.p3, it.p4, it.x, it.y, it.z,
            mission_type,
        )
    )  # fmt: skip


def _kind(m: Any) -> tuple:
    t = m.get_type()
    if t == "MISSION_ACK":
        return (t, m.type)
    if t == "STATUSTEXT":
        return (t, m.text.rstrip("\t\n"))
    return ("REQUEST", m.seq)


def _protocol_text(text: str) -> bool:
    """A STATUSTEXT of the mission protocol (not a sensor's: a busy host times PX4 SIH's out)."""
    return any(w in text.lower() for w in ("mission", "operation", "wpm"))


def _changes(kinds: list[tuple]) -> list[tuple]:
    """``kinds`` without repeats in a row (ArduPilot sends some requests twice)."""
    return [k for i, k in enumerate(kinds) if i == 0 or kinds[i - 1] != k]


@BOTH
def test_capabilities(answers) -> None:
    def caps(gs: Station, _ap: str) -> int:
        gs.request(
            M.MAVLink_command_long_message(gs.target, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        )
        return gs.recv("AUTOPILOT_VERSION", fresh=False).capabilities

    got = {k: caps(answers[k], "") for k in KINDS}
    # PX4's FTP serves no parameter file: the twin has no FTP as PX4 (test_ftp_parameter_file)
    lacks = NOT_IMPLEMENTED | (M.MAV_PROTOCOL_CAPABILITY_FTP if _autopilot(answers) == PX4 else 0)
    assert got["twin"] == got["sitl"] & ~lacks, f"twin {got['twin']:#x} sitl {got['sitl']:#x}"
    fence_rally = M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    assert got["sitl"] & fence_rally == fence_rally and got["sitl"] & M.MAV_PROTOCOL_CAPABILITY_FTP


@BOTH
def test_read_of_a_parameter_that_does_not_exist(answers) -> None:
    def script(gs: Station, _ap: str) -> list:
        gs.request(M.MAVLink_param_request_read_message(gs.target, 1, b"", 0))
        n = gs.recv("PARAM_VALUE", fresh=False).param_count
        out = []
        for name, index, label in ((b"NO_SUCH_PARAM", -1, "name"), (b"", n, "count"), (b"", 30000, "30000")):
            gs.request(M.MAVLink_param_request_read_message(gs.target, 1, name, index))
            got = collect(gs, ("PARAM_VALUE", "PARAM_ERROR"), 5.0)
            key = "param_id" if index < 0 else "param_index"
            want = name.decode() if index < 0 else index
            out.append(
                [(m.get_type(), label, getattr(m, "error", None)) for _t, m in got if getattr(m, key) == want]
            )
        return out

    got = agree(answers, script)
    assert len(got) == 3


@BOTH
def test_takeoff_while_disarmed(answers) -> None:
    def script(gs: Station, ap: str) -> tuple:
        t0 = gs.sim
        res = gs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 10.0 if ap == AP else 500.0)
        gs.wait_sim(3.0)
        texts = [x for x in gs.texts_since(t0) if "takeoff" in x.lower()]
        after = (res, gs.hb.custom_mode, gs.armed, texts)
        gs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *HOLD[ap], second_s=3.0)
        return after

    got = agree(answers, script)
    assert got[0] == (M.MAV_RESULT_ACCEPTED if _autopilot(answers) == PX4 else M.MAV_RESULT_FAILED)


@BOTH
def test_upload_of_none_and_clear_all(answers) -> None:
    def script(gs: Station, ap: str) -> dict:
        out: dict[str, Any] = {"at boot": count(gs)}
        gs.request(M.MAVLink_mission_count_message(gs.target, 1, 0, 0))
        out["count 0"] = [_kind(m) for _t, m in collect(gs, ("MISSION_ACK",), 3.0)]
        out["after count 0"] = count(gs)
        out["upload"] = gs.upload(_items(gs, ap))[0]
        gs.request(M.MAVLink_mission_clear_all_message(gs.target, 1, 0))
        out["clear"] = [_kind(m) for _t, m in collect(gs, ("MISSION_ACK",), 3.0)]
        out["after clear"] = count(gs)
        cur = gs.recv("MISSION_CURRENT", 5.0)
        out["current"] = (cur.seq, cur.total, cur.mission_state)
        return out

    got = agree(answers, script)
    assert got["count 0"] == [("MISSION_ACK", M.MAV_MISSION_ACCEPTED)] and got["after clear"] == 0


@BOTH
def test_item_sent_again_after_the_upload(answers) -> None:
    """The last item, then the first, sent again once the upload's ACCEPTED came (a ground station
    whose copy crossed the ACK, or whose ACK was lost): what the vehicle answers each with."""

    def script(gs: Station, ap: str) -> dict:
        items = _items(gs, ap)
        out: dict[str, Any] = {"upload": gs.upload(items)[0]}
        for name, seq in (("last again", len(items) - 1), ("first again", 0)):
            gs.catch_up()
            gs.inbox.clear()
            _send_item(gs, seq, items[seq])
            out[name] = [_kind(m) for _t, m in collect(gs, UPLOAD, 3.0) if _kind(m)[0] != "STATUSTEXT"]
        out["count"] = count(gs)
        return out

    got = agree(answers, script)
    assert got["upload"] == M.MAV_MISSION_ACCEPTED and got["count"] >= 3


def _stalled_upload(gs: Station, ap: str, sent: int, out_of_sequence: bool) -> dict:
    """MISSION_COUNT of the test mission, items 0 .. ``sent`` - 1 as asked for, then (with
    ``out_of_sequence``) item ``sent`` + 1 for the one asked for next; then silence: what the
    vehicle sends over :data:`GIVE_UP_S` simulated seconds."""
    items = _items(gs, ap)
    gs.request(M.MAVLink_mission_count_message(gs.target, 1, len(items), 0))
    t0 = gs.sim
    asked = None
    for k in range(sent + 1):
        asked = gs._next_of(UPLOAD[:2], 5.0)
        while asked is not None and asked.seq < k:  # one asked for twice (ArduPilot)
            asked = gs._next_of(UPLOAD[:2], 5.0)
        assert asked is not None and asked.seq == k
        if k < sent:
            t0 = gs.sim
            _send_item(gs, k, items[k])
    if out_of_sequence:
        _send_item(gs, sent + 1, items[sent + 1])
    seen = collect(gs, UPLOAD, GIVE_UP_S)
    kinds = [_kind(m) for _t, m in seen]
    acks = [t for t, m in seen if m.get_type() == "MISSION_ACK" and m.type != M.MAV_MISSION_INVALID_SEQUENCE]
    asks = [t for t, m in seen if m.get_type() != "MISSION_ACK" and m.get_type() != "STATUSTEXT"]
    # the give-up: its MISSION_ACK, else the last request asked again
    give_up = (acks or asks[-1:] or [t0])[0 if acks else -1] - t0  # s from the last item or the count
    return {
        "first ack": next((k for k in kinds if k[0] == "MISSION_ACK"), None),
        "asked after it": _asked_after_first_ack(kinds),
        "asked": sorted({k[1] for k in kinds if k[0] == "REQUEST"}),
        "asked again": len(asks) >= 2,
        "acks": _changes([k for k in kinds if k[0] == "MISSION_ACK"]),
        "texts": [k[1] for k in kinds if k[0] == "STATUSTEXT" and _protocol_text(k[1])],
        "give up": give_up,
    }


def _stalled_both(answers: dict[str, Station], ap: str, sent: int, out_of_sequence: bool) -> dict:
    """:func:`_stalled_upload` on the twin and on the SITL vehicle.  A STATUSTEXT is best effort on
    the SITL build's link (PX4 publishes its texts on the mavlink_log uORB topic, a queue of 8 that
    drops the oldest when full, and each goes out as one UDP datagram), so where the SITL vehicle
    sent only some of the twin's texts and everything else agrees, its upload is
    stalled again, up to twice, and the run that has them all is kept."""
    got = {k: _stalled_upload(answers[k], ap, sent, out_of_sequence) for k in KINDS}
    for _ in range(2):
        tw, si = got["twin"], got["sitl"]
        lost = set(si["texts"]) < set(tw["texts"])
        rest = {k for k in tw if k not in ("texts", "give up") and tw[k] != si[k]}
        if not lost or rest:
            break
        got["sitl"] = _stalled_upload(answers["sitl"], ap, sent, out_of_sequence)
    return got


def _asked_after_first_ack(kinds: list[tuple]) -> list[int]:
    """The seqs asked for after the first MISSION_ACK (all of them without one)."""
    first = next((i for i, k in enumerate(kinds) if k[0] == "MISSION_ACK"), -1)
    return sorted({k[1] for k in kinds[first + 1 :] if k[0] == "REQUEST"})


def _same_give_up(got: dict) -> None:
    tw, si = got["twin"].pop("give up"), got["sitl"].pop("give up")
    assert abs(tw - si) <= tolerance(si), f"gave up after {tw:.1f} s (twin), {si:.1f} s (SITL)"
    assert got["twin"] == got["sitl"], f"twin {got['twin']}\n sitl {got['sitl']}"


@BOTH
def test_item_out_of_sequence(answers) -> None:
    ap = _autopilot(answers)
    got = _stalled_both(answers, ap, 0, out_of_sequence=True)
    _same_give_up(got)
    first = ("MISSION_ACK", M.MAV_MISSION_INVALID_SEQUENCE) if ap == AP else None
    assert got["sitl"]["first ack"] == first and got["sitl"]["asked after it"] == [0]


@BOTH
def test_upload_abandoned_half_way(answers) -> None:
    ap = _autopilot(answers)
    got = _stalled_both(answers, ap, 1, out_of_sequence=False)
    _same_give_up(got)
    cancelled = [("MISSION_ACK", M.MAV_MISSION_OPERATION_CANCELLED)]
    assert got["sitl"]["acks"] == (cancelled if ap == AP else []) and got["sitl"]["asked"] == [1]


@BOTH
def test_mission_current_after_an_upload(answers) -> None:
    def script(gs: Station, ap: str) -> tuple:
        ack, _ = gs.upload(_items(gs, ap))
        gs.wait_sim(3.0)
        cur = gs.recv("MISSION_CURRENT", 5.0)
        return ack, cur.seq, cur.total, cur.mission_state, cur.mission_mode

    got = agree(answers, script)
    assert got[0] == M.MAV_MISSION_ACCEPTED and got[2] == 3


def _geo(gs: Station, mission_type: int) -> dict:
    """Upload 4 fence vertices (GLOBAL_INT) or 1 rally point (REL_INT, 20 m), read them back."""
    lat, lon = gs.state["lat"], gs.state["lon"]
    corners = [(1000, 1000), (1000, -1000), (-1000, -1000), (-1000, 1000)]
    if mission_type == M.MAV_MISSION_TYPE_FENCE:
        items = [Item(5001, M.MAV_FRAME_GLOBAL_INT, 4, x=lat + a, y=lon + b) for a, b in corners]
    else:
        items = [Item(5100, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=lat + 1000, y=lon + 1000, z=20.0)]
    out: dict[str, Any] = {"before": count(gs, mission_type)}
    gs.request(M.MAVLink_mission_count_message(gs.target, 1, len(items), mission_type))
    asked: list[tuple] = []
    while True:
        m = gs._next_of(UPLOAD[:3], 5.0)
        if m is not None and m.get_type() == "MISSION_ACK" and m.type == M.MAV_MISSION_INVALID_SEQUENCE:
            continue  # an item sent twice (ArduPilot asks for some twice)
        if m is None or m.get_type() == "MISSION_ACK":
            out["ack"] = None if m is None else (m.type, m.mission_type)
            break
        asked.append((m.get_type(), m.seq, m.mission_type))
        _send_item(gs, m.seq, items[m.seq], mission_type)
    out["asked"] = sorted(set(asked))
    listed = gs._ask(M.MAVLink_mission_request_list_message(gs.target, 1, mission_type), "MISSION_COUNT")
    out["after"] = None if listed is None else listed.count
    back = []
    for seq in range(out["after"] or 0):
        req = M.MAVLink_mission_request_int_message(gs.target, 1, seq, mission_type)
        it = gs._ask(req, "MISSION_ITEM_INT", lambda m, s=seq: m.seq == s)
        sent = items[seq]
        back.append(
            (it.command, it.frame, it.x - sent.x, it.y - sent.y, it.z, it.param1, it.mission_type)
            if it is not None
            else None
        )
    gs.send(M.MAVLink_mission_ack_message(gs.target, 1, 0, mission_type))
    out["items"] = back
    return out


@BOTH
def test_fence_and_rally_stored_and_read_back(answers) -> None:
    def script(gs: Station, _ap: str) -> dict:
        return {mt: _geo(gs, mt) for mt in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)}

    got = agree(answers, script)
    assert got[M.MAV_MISSION_TYPE_FENCE]["after"] == 4 and got[M.MAV_MISSION_TYPE_RALLY]["after"] == 1


FTP_HEAD = struct.Struct("<HBBBBBBI")
OPEN_RO, BURST_READ, TERMINATE, FTP_ACK, FTP_NAK = 4, 15, 1, 128, 129
#: param.pck type -> (MAV_PARAM_TYPE, struct format)
PCK_TYPES = {
    1: (M.MAV_PARAM_TYPE_INT8, "<b"),
    2: (M.MAV_PARAM_TYPE_INT16, "<h"),
    3: (M.MAV_PARAM_TYPE_INT32, "<i"),
}
PCK_TYPES[4] = (M.MAV_PARAM_TYPE_REAL32, "<f")
_FTP_SEQ = itertools.count(1)  # a request with the seq of the one before gets that one's answer again


def _ftp(
    gs: Station, opcode: int, data: bytes = b"", offset: int = 0, size: int = 0, session: int = 0
) -> list[tuple]:
    """One FTP request; its replies within :data:`station.ANSWER_S` (a burst: until its NAK or its
    last reply), each (opcode, req_opcode, offset, data, session)."""
    head = FTP_HEAD.pack(next(_FTP_SEQ), session, opcode, size or len(data), 0, 0, 0, offset)
    gs.request(
        M.MAVLink_file_transfer_protocol_message(0, gs.target, 1, list((head + data).ljust(251, b"\0")))
    )
    out: list[tuple] = []
    while True:
        m = gs.recv("FILE_TRANSFER_PROTOCOL", 5.0, fresh=False)
        if m is None:
            return out
        b = bytes(m.payload)
        _s, ses, op, n, req, last, _p, off = FTP_HEAD.unpack_from(b)
        if req != opcode:
            continue
        out.append((op, req, off, b[FTP_HEAD.size : FTP_HEAD.size + n], ses))
        if opcode != BURST_READ or op == FTP_NAK or last:
            return out


def _unpack_params(f: bytes) -> tuple[int, int, int, dict[str, tuple[int, float]]]:
    """(magic, count, total, {name: (MAV_PARAM_TYPE, value)}) of an ``@PARAM/param.pck`` (the layout
    MAVProxy's param_ftp reads: zero bytes between parameters are padding)."""
    magic, n, total = struct.unpack_from("<HHH", f)
    out, last, i = {}, b"", 6
    while i < len(f):
        if f[i] == 0:
            i += 1
            continue
        kind, lens = f[i], f[i + 1]
        ptype, fmt = PCK_TYPES[kind & 0x0F]
        common, suffix = lens & 0x0F, (lens >> 4) + 1
        name = last[:common] + f[i + 2 : i + 2 + suffix]
        i += 2 + suffix
        size = struct.calcsize(fmt)
        out[name.decode()] = (ptype, struct.unpack_from(fmt, f, i)[0])
        i += size + (size if magic == 0x671C and kind >> 4 & 1 else 0)
        last = name
    return magic, n, total, out


@BOTH
def test_ftp_parameter_file(answers) -> None:
    """ArduPilot serves ``@PARAM/param.pck`` by MAVLink FTP (MAVProxy and Mission Planner read the
    parameters so); PX4 has no such file (its ground stations read PARAM_REQUEST_LIST)."""

    def script(gs: Station, ap: str) -> dict:
        opened = _ftp(gs, OPEN_RO, b"@PARAM/param.pck\0")
        if not opened or opened[0][0] != FTP_ACK:
            return {"served": False}
        size, session = struct.unpack("<I", opened[0][3][:4])[0], opened[0][4]
        chunks: dict[int, bytes] = {}
        for _ in range(20):  # bursts from where the last one ended (ArduPilot's hold 500 replies)
            burst = _ftp(gs, BURST_READ, offset=sum(map(len, chunks.values())), size=200, session=session)
            chunks.update((off, data) for op, _r, off, data, _s in burst if op == FTP_ACK)
            if not burst or burst[-1][0] == FTP_NAK:
                break
        _ftp(gs, TERMINATE, session=session)
        f = b"".join(chunks[k] for k in sorted(chunks))
        magic, n, total, params = _unpack_params(f)
        gs.request(M.MAVLink_param_request_read_message(gs.target, 1, b"", 0))
        count_ = gs.recv("PARAM_VALUE", fresh=False).param_count
        names = ("DISARM_DELAY", "MIS_OPTIONS", "LAND_ALT_LOW", "WPNAV_SPEED_UP", "LAND_SPEED")
        read = {k: gs.get_param(k) for k in names}
        return {
            "served": True,
            "size at open": size >= len(f),  # ArduPilot's is an upper bound
            "header": (hex(magic), n == total == count_ == len(params)),
            "types": {k: params[k][0] for k in names},
            "as read": all(params[k] == (v.param_type, v.param_value) for k, v in read.items()),
            "defaults": {k: params[k][1] for k in names[:3]},
        }

    got = agree(answers, script)
    assert got["served"] == (_autopilot(answers) == AP)


def _until_not_rejected(gs: Station, cmd: int, *params: float) -> int | None:
    """COMMAND_LONG ``cmd``, sent again each simulated second while TEMPORARILY_REJECTED (PX4 busy
    with a fresh upload, or a landing just done): the answer it then gives."""
    for _ in range(20):
        res = gs.command(cmd, *params)
        if res != M.MAV_RESULT_TEMPORARILY_REJECTED:
            return res
        gs.wait_sim(1.0)
    return res


def _land(gs: Station) -> None:
    """NAV_LAND; wait until disarmed on the ground and ready again (PX4 refuses to start or arm for
    a while after a landing)."""
    gs.command(M.MAV_CMD_NAV_LAND)
    gs.until(lambda: not gs.armed and gs.state["landed"] == M.MAV_LANDED_STATE_ON_GROUND, 60.0)
    gs.until(lambda: gs.hb.system_status == M.MAV_STATE_STANDBY, 30.0)
    gs.wait_sim(5.0)


@pytest.mark.parametrize("answers", [PX4], indirect=True)
def test_px4_arming_in_auto_takeoff_takes_off(answers) -> None:
    """NAV_TAKEOFF disarmed leaves PX4 in AUTO.TAKEOFF on the ground; arming then takes off (to
    MIS_TAKEOFF_ALT); landed again before the next case."""

    def script(gs: Station, _ap: str) -> tuple:
        tk = gs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
        gs.wait_sim(2.0)
        mode = gs.hb.custom_mode
        arm = _until_not_rejected(gs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        in_air = gs.until(lambda: gs.state["landed"] == M.MAV_LANDED_STATE_IN_AIR, 20.0)
        _land(gs)
        return tk, mode, arm, in_air

    got = agree(answers, script)
    assert got == (M.MAV_RESULT_ACCEPTED, 0x02040000, M.MAV_RESULT_ACCEPTED, True)


@BOTH
def test_mission_start_on_the_ground_from_item_1(answers) -> None:
    """Last in the module: PX4 arms and flies."""

    def script(gs: Station, ap: str) -> tuple:
        items = _items(gs, ap)
        ack, _ = gs.upload(items)
        gs.wait_sim(3.0)
        res = _until_not_rejected(gs, M.MAV_CMD_MISSION_START, 1, len(items) - 1)
        gs.wait_sim(3.0)
        out = (ack, res, gs.armed, gs.hb.custom_mode)
        if gs.armed:
            _land(gs)
        return out

    got = agree(answers, script)
    assert got[0] == M.MAV_MISSION_ACCEPTED
    if _autopilot(answers) == AP:
        assert got[1:3] == (M.MAV_RESULT_DENIED, False)
