"""Flight logs for ``uav-twin calibrate``: one :class:`Flight` per vehicle, whatever wrote the log.

Readers: a uav-twin MCAP (:class:`~missions.mcaplog.LogReader`: SYS_STATUS / BATTERY_STATUS current
and voltage, or consumed energy, and GLOBAL_POSITION_INT), an ArduPilot DataFlash ``.bin``
(pymavlink's DFReader: BAT Volt/Curr, POS) and a PX4 ``.ulg`` (pyulog: battery_status,
vehicle_local_position).  Units: time s since the log's first sample, altitude m above the
vehicle's lowest sample, speeds m/s (vertical positive up), power W, energy Wh.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from uav_twin.twin.model.errors import UavTwinError

Float = NDArray[np.float64]

#: What a log without battery data needs (the one-line fix of that error).
NEEDS_BATTERY = "a log with the vehicle's battery current and voltage (or consumed energy)"


@dataclass(frozen=True)
class Flight:
    """One vehicle's flight: kinematics resampled onto the power samples' times."""

    name: str  # "LOG" or "LOG uav<i>"
    t_s: Float
    alt_m: Float
    v_h: Float  # horizontal speed, m/s
    v_z: Float  # vertical speed, m/s, up positive
    power_w: Float  # electrical power drawn from the battery, W
    capacity_wh: float | None = None  # battery capacity where the log states it


def read_flights(path: str | Path) -> list[Flight]:
    """Every vehicle's :class:`Flight` in the log at ``path`` (MCAP, DataFlash ``.bin``, ``.ulg``)."""
    p = Path(path)
    if not p.is_file():
        raise UavTwinError(f"{p}: no such log (give a uav-twin .mcap, an ArduPilot .bin or a PX4 .ulg)")
    head = p.read_bytes()[:16]
    if head.startswith(b"\x89MCAP"):
        return _read_mcap(p)
    if head.startswith(b"ULog\x01\x12\x35"):
        return [_read_ulog(p)]
    if head[:2] == b"\xa3\x95":
        return [_read_dataflash(p)]
    raise UavTwinError(
        f"{p}: not a flight log uav-twin reads "
        "(give a uav-twin .mcap, an ArduPilot DataFlash .bin or a PX4 .ulg)"
    )


def _flight(name: str, pw: tuple, kin: tuple, capacity_wh: float | None) -> Flight:
    """Pair power samples (t, W) with kinematics samples (t, alt, v_h, v_z) on the power's times."""
    tp, w = (np.asarray(a, dtype=float) for a in pw)
    tk, alt, vh, vz = (np.asarray(a, dtype=float) for a in kin)
    if tp.size < 2 or not np.isfinite(w).any():
        raise UavTwinError(
            f"{name}: no battery data (current and voltage or consumed energy); {NEEDS_BATTERY}"
        )
    if tk.size < 2:
        raise UavTwinError(f"{name}: no position data; a log with the vehicle's altitude and speeds")
    keep = np.isfinite(w) & (tp >= tk[0]) & (tp <= tk[-1])
    tp, w = tp[keep], w[keep]
    t0 = tk[0]
    alt = alt - np.nanmin(alt)
    return Flight(
        name=name,
        t_s=tp - t0,
        alt_m=np.interp(tp, tk, alt),
        v_h=np.interp(tp, tk, vh),
        v_z=np.interp(tp, tk, vz),
        power_w=w,
        capacity_wh=capacity_wh,
    )


def _rate(t: Float, e_wh: Float) -> tuple[Float, Float]:
    """Power (W) from a consumed-energy series (Wh): its difference quotient at the midpoints."""
    t, e = np.asarray(t, dtype=float), np.asarray(e_wh, dtype=float)
    step = np.diff(t) > 0
    dt, de = np.diff(t)[step], np.diff(e)[step]
    return (t[1:][step] + t[:-1][step]) / 2.0, de / dt * 3600.0


# --------------------------------------------------------------------------- uav-twin MCAP
def _read_mcap(p: Path) -> list[Flight]:
    from uav_twin.missions.mcaplog import LogReader

    wanted = ("SYS_STATUS", "BATTERY_STATUS", "GLOBAL_POSITION_INT", "NAMED_VALUE_FLOAT")
    rows: dict[str, dict[str, list]] = {}
    reader = LogReader(p)
    for cid, t_ns, data in reader.records():
        topic = reader.channels[cid][0]
        parts = topic.split("/")
        if len(parts) != 4 or parts[2] != "mavlink" or parts[3] not in wanted:
            continue
        rows.setdefault(parts[1], {}).setdefault(parts[3], []).append((t_ns / 1e9, json.loads(data)))
    if not rows:
        raise UavTwinError(f"{p}: an MCAP without vehicle telemetry; {NEEDS_BATTERY} and GLOBAL_POSITION_INT")
    flights, errors = [], []
    by_index = sorted(rows.items(), key=lambda kv: (len(kv[0]), kv[0]))  # uav2 before uav10
    for uav, msgs in by_index:  # a vehicle that never flew has no power to fit: left out
        try:
            flights.append(_mcap_flight(f"{p.name} {uav}", msgs))
        except UavTwinError as err:
            errors.append(err)
    if not flights:
        raise errors[0]
    return flights


def _mcap_power(msgs: dict[str, list]) -> tuple[Float, Float]:
    """(t, W): SYS_STATUS V*I, else BATTERY_STATUS V*I, else the rate of consumed energy."""
    sys_ = [(t, d["voltage_battery"], d["current_battery"]) for t, d in msgs.get("SYS_STATUS", [])]
    sys_ = [(t, v, i) for t, v, i in sys_ if 0 < v < 65535 and i != -1]  # -1: unknown; < 0: charging
    if len(sys_) >= 2 and any(i > 0 for _, _, i in sys_):
        t, v, i = np.array(sys_, dtype=float).T
        return t, v / 1e3 * i / 1e2
    bat = msgs.get("BATTERY_STATUS", [])
    vi = [(t, d["voltages"][0], d["current_battery"]) for t, d in bat]
    vi = [(t, v, i) for t, v, i in vi if 0 < v < 65535 and i != -1]
    if len(vi) >= 2 and any(i > 0 for _, _, i in vi):
        t, v, i = np.array(vi, dtype=float).T
        return t, v / 1e3 * i / 1e2
    e = [(t, d["energy_consumed"] / 36.0) for t, d in bat if d.get("energy_consumed", -1) >= 0]
    if len(e) < 2 or e[-1][1] <= e[0][1]:
        e = [(t, d["value"]) for t, d in msgs.get("NAMED_VALUE_FLOAT", []) if d["name"] == "E_USED"]
    if len(e) >= 2 and e[-1][1] > e[0][1]:
        t, wh = np.array(e, dtype=float).T
        return _rate(t, wh)
    return np.zeros(0), np.zeros(0)


def _mcap_flight(name: str, msgs: dict[str, list]) -> Flight:
    gpi = msgs.get("GLOBAL_POSITION_INT", [])
    kin = np.array(
        [(t, d["relative_alt"] / 1e3, np.hypot(d["vx"], d["vy"]) / 1e2, -d["vz"] / 1e2) for t, d in gpi],
        dtype=float,
    ).reshape(-1, 4)
    nvf = msgs.get("NAMED_VALUE_FLOAT", [])
    caps = [d["value"] for _, d in nvf if d["name"] == "BATT_CAP"]
    t, w = _mcap_power(msgs)
    harv = np.array([(tt, d["value"]) for tt, d in nvf if d["name"] == "P_HARV"], dtype=float).reshape(-1, 2)
    if harv.shape[0] >= 2 and t.size:  # the battery's power is net of the harvest: add it back
        w = w + np.interp(t, harv[:, 0], harv[:, 1])
    return _flight(name, (t, w), tuple(kin.T), float(caps[-1]) if caps else None)


# --------------------------------------------------------------------------- ArduPilot DataFlash
def _read_dataflash(p: Path) -> Flight:
    from pymavlink import DFReader

    try:
        log = DFReader.DFReader_binary(str(p), zero_time_base=True)
    except Exception as err:
        raise UavTwinError(f"{p}: not a readable DataFlash log ({type(err).__name__})") from None
    bat, pos, cap_mah = [], [], None
    while True:
        try:
            m = log.recv_match(type=["BAT", "POS", "PARM"])
        except Exception:
            break  # a log cut short ends at its last whole message
        if m is None:
            break
        kind = m.get_type()
        if kind == "BAT" and getattr(m, "Instance", 0) == 0:
            bat.append((m.TimeUS / 1e6, m.Volt * m.Curr, m.Volt))
        elif kind == "POS":
            pos.append((m.TimeUS / 1e6, m.Lat, m.Lng, m.Alt))
        elif kind == "PARM" and m.Name == "BATT_CAPACITY":
            cap_mah = float(m.Value)
    tp, w, volt = np.array(bat, dtype=float).reshape(-1, 3).T
    if tp.size and not (w > 0).any():
        tp, w = np.zeros(0), np.zeros(0)
    kin = _kinematics_from_geodetic(np.array(pos, dtype=float).reshape(-1, 4))
    return _flight(p.name, (tp, w), kin, _pack_wh(cap_mah, volt))


def _pack_wh(cap_mah: float | None, volt: Float) -> float | None:
    """A pack's capacity, Wh: its stated charge (mAh) at the flight's mean voltage."""
    v = np.asarray(volt, dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    return float(cap_mah) / 1e3 * float(v.mean()) if cap_mah and cap_mah > 0 and v.size else None


def _kinematics_from_geodetic(pos: Float, smooth_s: float = 1.0) -> tuple[Float, ...]:
    """(t, alt, v_h, v_z) from (t, lat deg, lon deg, alt m) samples: speeds by central differences
    over about ``smooth_s`` seconds on a local flat-earth frame."""
    if pos.shape[0] < 3:
        return (np.zeros(0),) * 4
    t, lat, lon, alt = pos.T
    keep = np.concatenate([[True], np.diff(t) > 0])
    t, lat, lon, alt = t[keep], lat[keep], lon[keep], alt[keep]
    r = 6_371_000.0
    x = np.radians(lon - lon[0]) * r * np.cos(np.radians(lat[0]))
    y = np.radians(lat - lat[0]) * r
    dt = float(np.median(np.diff(t)))
    k = max(1, round(smooth_s / max(dt, 1e-3) / 2))
    lo, hi = np.clip(np.arange(t.size) - k, 0, t.size - 1), np.clip(np.arange(t.size) + k, 0, t.size - 1)
    span = np.maximum(t[hi] - t[lo], 1e-6)
    v_h = np.hypot(x[hi] - x[lo], y[hi] - y[lo]) / span
    v_z = (alt[hi] - alt[lo]) / span
    return t, alt, v_h, v_z


# --------------------------------------------------------------------------- PX4 ULog
def _read_ulog(p: Path) -> Flight:
    try:
        from pyulog import ULog
    except ImportError:
        raise UavTwinError(f"{p}: reading a PX4 .ulg needs pyulog (pip install pyulog)") from None
    try:
        ulog = ULog(str(p), ["battery_status", "vehicle_local_position"])
    except Exception as err:
        raise UavTwinError(f"{p}: not a readable ULog ({type(err).__name__})") from None
    topics = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    bat, lpos = topics.get("battery_status"), topics.get("vehicle_local_position")
    pw: tuple = (np.zeros(0), np.zeros(0))
    if bat is not None and "voltage_v" in bat and "current_a" in bat:
        w = bat["voltage_v"] * bat["current_a"]
        ok = (bat["current_a"] >= 0) & np.isfinite(w)
        if (w[ok] > 0).any():
            pw = (bat["timestamp"][ok] / 1e6, w[ok])
    kin: tuple = (np.zeros(0),) * 4
    if lpos is not None:
        kin = (
            lpos["timestamp"] / 1e6,
            -lpos["z"],
            np.hypot(lpos["vx"], lpos["vy"]),
            -lpos["vz"],
        )
    volt = bat["voltage_v"] if bat is not None and "voltage_v" in bat else np.zeros(0)
    return _flight(p.name, pw, kin, _pack_wh(ulog.initial_parameters.get("BAT1_CAPACITY"), volt))
