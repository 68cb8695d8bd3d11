"""What a fleet reports about itself: its counters (:func:`fleet_stats`) and one line per vehicle
(:func:`describe_link`: where it listens and sends, signing, link faults, scheduled faults)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from uav_twin.twin.emulator.faults import VehicleFault
from uav_twin.twin.emulator.link import VehicleLink
from uav_twin.twin.emulator.netem import LinkFaults

#: the per-vehicle counters the fleet sums (stats key -> counters key)
_SUMMED = {
    "rx_messages": "rx_messages",
    "rx_dropped": "rx_dropped",
    "rx_bad": "rx_bad",
    "rx_wrong_target": "rx_wrong_target",
    "rx_rejected": "rx_rejected",
    "rx_errors": "rx_errors",
    "cmd_refused": "cmd_refused",
    "mission_refused": "mission_refused",
    "tx_lost": "tx_link_dropped",  # link faults: datagrams lost on the way
    "rx_lost": "rx_link_dropped",
    "tx_unplugged": "tx_unplugged",
    "rx_unplugged": "rx_unplugged",
}


def fleet_stats(links: Sequence[VehicleLink], turns: int, max_turn_s: float, sim_s: float) -> dict[str, Any]:
    """Counters since start: frames / datagrams / bytes sent, worst heartbeat gap (wall s),
    what was received and dropped (bad = garbage / bad CRC / truncated, wrong_target,
    rejected = unsigned or badly signed), link-fault losses, the loop's ``turns`` and longest
    turn (wall s), the simulated time ``sim_s``, and ``vehicles``: one dict of counters per vehicle
    (:meth:`twin.emulator.link.VehicleLink.counters`)."""
    per = [lk.counters() for lk in links]
    out: dict[str, Any] = {
        "frames_sent": float(sum(lk.frames_sent for lk in links)),
        "datagrams_sent": float(sum(lk.datagrams_sent for lk in links)),
        "bytes_sent": float(sum(lk.bytes_sent for lk in links)),
    }
    for key, counter in _SUMMED.items():
        out[key] = float(sum(c[counter] for c in per))
    out.update(
        heartbeat_max_gap_s=max((lk.hb_max_gap for lk in links), default=0.0),
        turns=float(turns),
        max_turn_s=max_turn_s,
        sim_s=sim_s,
        vehicles=per,
    )
    return out


def describe_link(
    link: VehicleLink,
    autopilot: str,
    listens: str,
    sends_to: str,
    signing: bool,
    link_faults: LinkFaults | None,
    faults: Sequence[VehicleFault],
) -> str:
    """One line for one vehicle: its personality ``autopilot``, where it ``listens`` and where it
    ``sends_to`` (host:port), whether it signs (``signing``: the fleet has a key), its link faults and
    its scheduled ``faults``."""
    line = (
        f"UAV {link.sysid}: {autopilot}, sysid {link.sysid} compid 1, "
        f"listens on {listens}, sends to {sends_to}"
    )
    if signing:
        line += ", signed" if link.signed else ", UNSIGNED"
    if link_faults is not None and link_faults.active:
        line += ", link faults " + ",".join(
            f"{k}={getattr(link_faults, k):g}"
            for k in ("loss", "delay", "jitter", "duplicate", "reorder")
            if getattr(link_faults, k)
        )
    for f in faults:
        h, r = divmod(f.at_s, 3600.0)
        what = f.kind if f.kind != "capacity" else f"capacity {100 * f.value:g} %"
        line += f", fault {what} at {int(h):02d}:{int(r // 60):02d}:{r % 60:02.0f}"
    return line
