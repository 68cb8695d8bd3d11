"""Benchmark: the twin under faults and hostile input.

Sections (``--only NAME`` runs one):

* ``fuzz`` - hostile input (random bytes, MAVLink magic runs, truncated frames, bad CRCs, valid
  frames of random types with random fields, commands for other targets) sent to every
  vehicle's port for ``--fuzz-s`` seconds (default 30) while the vehicles fly a mission.  Half the
  fleet signs (``signing_key``), half does not.  Prints heartbeats and their worst gap, what the
  twin accepted / dropped per kind, whether each vehicle still holds its mission and flies, and
  whether a mission upload right after works.
* ``link`` - heartbeats and a mission upload through 5 / 20 / 40 % loss both ways (the vehicle
  re-requests, the ground station resends on silence), and 100 ms delay.

Faults on the executor's side (executor kill, re-planning, served users) are measured by
bench/bench_run.py and the missions tests.  Usage::

    .venv/bin/python bench/bench_faults.py [--only fuzz|link] [--fuzz-s 30] [--uavs 4]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' support module

from pymavlink.dialects.v20 import common as M  # noqa: E402, N812

from support import BENCH_PORTS, DAY_PARAMS, Gcs, free_base_port, fuzz_fleet, schedule_mission  # noqa: E402
from uav_twin.twin.emulator.fleet import FleetEmulator  # noqa: E402
from uav_twin.twin.emulator.netem import LinkFaults  # noqa: E402
from uav_twin.twin.emulator.signing import enable_signing  # noqa: E402
from uav_twin.twin.model.scenario import Scenario  # noqa: E402

KEY = bytes(range(32))


def _upload(gcs: Gcs, items: list[tuple], timeout: float = 30.0) -> tuple[int, int]:
    """Upload, resending on 0.6 s of silence; DENIED is retried.  Returns (MISSION_ACK, resends)."""
    resends = 0
    deadline = time.monotonic() + timeout
    last = M.MAVLink_mission_count_message(gcs.target, 1, len(items), 0)
    gcs.queue.clear()
    gcs.send(last)
    while time.monotonic() < deadline:
        try:
            m = gcs.recv(
                lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK") and m.target_system == 255,
                0.6,
            )
        except TimeoutError:
            gcs.send(last)
            resends += 1
            continue
        if m.get_type() == "MISSION_ACK":
            if m.type == M.MAV_MISSION_DENIED:
                time.sleep(0.5)
                last = M.MAVLink_mission_count_message(gcs.target, 1, len(items), 0)
                gcs.send(last)
                resends += 1
                continue
            return m.type, resends
        if m.seq >= len(items):
            continue
        cmd, fr, p1, p2, p3, p4, x, y, z = items[m.seq]
        last = M.MAVLink_mission_item_int_message(
            gcs.target, 1, m.seq, fr, cmd, 0, 1, p1, p2, p3, p4, x, y, z, 0
        )
        gcs.send(last)
    return -1, resends


def bench_fuzz(n: int, seconds: float) -> None:
    s = Scenario()
    base = free_base_port(n, ports=BENCH_PORTS)
    signed = set(range(n // 2))
    unsigned = set(range(n)) - signed
    items = schedule_mission(s, [0] * 6 + [2] * 8 + [1] * 4 + [0] * 6)
    with FleetEmulator(
        s,
        n_uavs=n,
        base_port=base,
        speed=720.0,
        start_paused=True,
        signing_key=KEY,
        unsigned_uavs=unsigned,
        params=DAY_PARAMS,
    ) as fleet:
        gcss = [Gcs(base + i, target=i + 1) for i in range(n)]
        for i, g in enumerate(gcss):
            if i in signed:
                enable_signing(g.mav, KEY, link_id=i + 1)
            g.wait_heartbeat(3.0)
            assert _upload(g, items)[0] == M.MAV_MISSION_ACCEPTED
        for g in gcss:
            assert g.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
        ids = [v.mission_id for v in fleet.vehicles]
        t0 = time.monotonic()
        res = fuzz_fleet(fleet, gcss, seconds, seed=1)
        wall = time.monotonic() - t0
        st = fleet.stats()
        print(f"fuzz: {n} UAVs ({len(signed)} signed), {wall:.1f} s, speed 720, flying a day mission")
        print(f"  hostile datagrams sent        {res['sent']:>9,}  ({res['sent'] / wall:,.0f}/s)")
        print(f"  twin alive                    {fleet.running and fleet.error is None}")
        print(
            f"  heartbeats per vehicle        {res['heartbeats']}  (expected ~{2 * wall:.0f}); "
            f"worst gap {res['hb_max_gap_s']:.2f} s at the client, "
            f"{st['heartbeat_max_gap_s']:.2f} s in the twin"
        )
        print(
            f"  twin received / dropped       {st['rx_messages']:,.0f} accepted; "
            f"dropped {st['rx_bad']:,.0f} bad "
            f"(garbage, CRC, truncated), {st['rx_wrong_target']:,.0f} other targets, "
            f"{st['rx_rejected']:,.0f} unsigned / badly signed, {st['rx_errors']:,.0f} handler errors; "
            f"refused {st['cmd_refused']:,.0f} commands, {st['mission_refused']:,.0f} mission items / uploads"
        )
        print("  per vehicle: signed  accepted  bad     wrong-target  rejected  mission intact  sim h")
        for i, c in enumerate(st["vehicles"]):
            v = fleet.vehicles[i]
            print(
                f"    UAV {i + 1}      {'yes' if c['signed'] else 'no ':3}   "
                f"{c['rx_messages']:>8,} {c['rx_bad']:>7,}"
                f" {c['rx_wrong_target']:>9,}  {c['rx_rejected']:>9,}  "
                f"{'yes' if v.mission_id == ids[i] else 'NO (changed by hostile valid commands)':<14}  "
                f"{v.t / 3600:.2f}"
            )
        ok = []
        for g in gcss:
            time.sleep(0.2)
            g.poll()
            ack, _resends = _upload(g, items)
            ok.append(ack == M.MAV_MISSION_ACCEPTED)
        print(f"  upload right after            {sum(ok)}/{n} accepted")
        for g in gcss:
            g.close()


def bench_link() -> None:
    s = Scenario()
    items = schedule_mission(s, [0] * 6 + [2] * 8 + [1] * 4 + [0] * 6)
    print("link faults (both directions): heartbeats in 5 s and a mission upload of", len(items), "items")
    print("  fault                                 heartbeats  upload  GCS resends  upload s  lost out/in")
    for spec in (
        "",
        "loss=0.05",
        "loss=0.2",
        "loss=0.4",
        "delay=100,jitter=20",
        "loss=0.2,duplicate=0.05,reorder=0.1",
    ):
        base = free_base_port(1, ports=BENCH_PORTS)
        lf = LinkFaults.parse(spec) if spec else None
        with (
            FleetEmulator(
                s, n_uavs=1, base_port=base, speed=None, start_paused=True, link_faults=lf
            ) as fleet,
            Gcs(base) as g,
        ):
            g.wait_heartbeat(5.0)
            n_hb = 0
            end = time.monotonic() + 5.0
            while time.monotonic() < end:
                n_hb += sum(1 for m in g.poll() if m.get_type() == "HEARTBEAT")
            t0 = time.monotonic()
            ack, resends = _upload(g, items, timeout=60.0)
            dt = time.monotonic() - t0
            st = fleet.stats()
            ok = (
                "ok"
                if ack == M.MAV_MISSION_ACCEPTED and len(fleet.vehicles[0].mission) == len(items)
                else "FAIL"
            )
            print(
                f"  {spec or 'none':<38}{n_hb:>6}      {ok:<6}  {resends:>6}     {dt:>6.1f}    "
                f"{st['tx_lost']:.0f}/{st['rx_lost']:.0f}"
            )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("fuzz", "link"))
    ap.add_argument("--fuzz-s", type=float, default=30.0)
    ap.add_argument("--uavs", type=int, default=4)
    args = ap.parse_args()
    if args.only in (None, "fuzz"):
        bench_fuzz(args.uavs, args.fuzz_s)
    if args.only in (None, "link"):
        bench_link()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
