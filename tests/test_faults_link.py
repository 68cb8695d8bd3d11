"""Link faults in the twin over real loopback UDP: loss, delay, duplication per vehicle
(both directions, seeded twin.emulator.netem.ImpairedLink), an unplugged link, counters in fleet.stats()."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from support import LINK_LOST_S, Gcs, free_base_port, schedule_mission
from uav_twin.twin.emulator.fleet import FleetEmulator
from uav_twin.twin.emulator.netem import LinkFaults
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import Scenario

M = mavlink


def _count_heartbeats(gcss: list[Gcs], seconds: float) -> list[list[float]]:
    times: list[list[float]] = [[] for _ in gcss]
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for i, g in enumerate(gcss):
            for m in g.poll():
                if m.get_type() == "HEARTBEAT":
                    times[i].append(time.monotonic())
    return times


def _lossy_upload(gcs: Gcs, items: list[tuple], timeout: float = 20.0) -> tuple[int, int]:
    """A GCS upload that resends on silence, as the mission protocol says; returns (ack, resends)."""
    resends = 0
    last_sent: object = M.MAVLink_mission_count_message(gcs.target, 1, len(items), 0)
    gcs.send(last_sent)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            m = gcs.recv(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"), 0.6)
        except TimeoutError:
            gcs.send(last_sent)  # nothing heard: resend what we sent last
            resends += 1
            continue
        if m.get_type() == "MISSION_ACK":
            return m.type, resends
        cmd, fr, p1, p2, p3, p4, x, y, z = items[m.seq]
        last_sent = M.MAVLink_mission_item_int_message(
            gcs.target, 1, m.seq, fr, cmd, 0, 1, p1, p2, p3, p4, x, y, z, 0
        )
        gcs.send(last_sent)
    raise TimeoutError("lossy upload")


def test_loss_delay_duplicate_per_vehicle() -> None:
    base = free_base_port(3)
    faults = {
        0: LinkFaults(loss=0.3),
        1: LinkFaults(delay=150.0, jitter=10.0),
        2: LinkFaults(duplicate=1.0),
    }
    with FleetEmulator(
        Scenario(), n_uavs=4, base_port=base, speed=None, start_paused=True, link_faults=faults
    ) as f:
        gcss = [Gcs(base + i, target=i + 1) for i in range(4)]
        try:
            for g in gcss[1:]:
                g.wait_heartbeat(3.0)
            times = _count_heartbeats(gcss, 3.0)
            n = [len(t) for t in times]
            assert 6 <= n[3] <= 8  # clean link: 2 Hz
            assert n[0] < n[3]  # 30 % lost
            # every datagram twice (+- one heartbeat at each edge of the counting window)
            assert 2 * n[3] - 2 <= n[2] <= 2 * n[3] + 2
            # delay: a command round trip on link 1 takes 2 x 150 ms (+- jitter)
            t0 = time.monotonic()
            assert gcss[1].command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            assert time.monotonic() - t0 > 0.27
            assert gcss[3].command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            st = f.stats()
            v = st["vehicles"]
            assert v[0]["tx_link_dropped"] > 0 and st["tx_lost"] == v[0]["tx_link_dropped"]
            assert v[1]["tx_link_delayed"] > 0 and v[1]["rx_link_delayed"] >= 1
            assert v[2]["tx_link_duplicated"] > 0
            assert v[2]["tx_link_passed"] == 2 * v[2]["tx_link_duplicated"]  # exactly twice each
            assert v[3]["tx_link_passed"] == 0 and v[3]["tx_link_dropped"] == 0  # not impaired
            # the mission protocol gets through 30 % loss both ways (the vehicle re-requests,
            # the GCS resends)
            items = schedule_mission(f.scenario, [0] * 6 + [2] * 8 + [0] * 2 + [1] * 2 + [0])
            ack, resends = _lossy_upload(gcss[0], items)
            assert ack == M.MAV_MISSION_ACCEPTED and len(f.vehicles[0].mission) == len(items)
            print(f"upload of {len(items)} items over 30 % loss: {resends} GCS resends, stats {v[0]}")
        finally:
            for g in gcss:
                g.close()


def test_unplugged_link_is_silent_then_back() -> None:
    base = free_base_port(2)
    with FleetEmulator(Scenario(), n_uavs=2, base_port=base, speed=None, start_paused=True) as f:
        gcss = [Gcs(base + i, target=i + 1) for i in range(2)]
        try:
            for g in gcss:
                g.wait_heartbeat(3.0)
            f.unplug(0, 1.5)
            t_unplug = time.monotonic()
            gcss[0].send(
                M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            )
            times = _count_heartbeats(gcss, 1.2)
            assert [t for t in times[0] if t > t_unplug + 0.05] == [] and len(times[1]) >= 2
            assert not f.vehicles[0].armed  # the command never arrived
            c = f.stats()["vehicles"][0]
            assert c["down"] and c["tx_unplugged"] >= 2 and c["rx_unplugged"] == 1
            hb = gcss[0].wait_heartbeat(2.0)  # plugged back by itself after 1.5 s
            assert hb.get_srcSystem() == 1 and time.monotonic() - t_unplug >= 1.4
            assert not f.stats()["vehicles"][0]["down"]
            assert gcss[0].command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            # set_link_down: until told otherwise
            f.set_link_down(1, True)
            time.sleep(0.8)
            gcss[1].poll()
            assert [m for m in gcss[1].poll() if m.get_type() == "HEARTBEAT"] == []
            f.set_link_down(1, False)
            gcss[1].wait_heartbeat(2.0)
            assert f.stats()["heartbeat_max_gap_s"] < LINK_LOST_S  # the vehicle kept beating meanwhile
        finally:
            for g in gcss:
                g.close()


def test_link_fault_arguments() -> None:
    with pytest.raises(UavTwinError, match="out of range"):
        FleetEmulator(Scenario(), n_uavs=2, link_faults={2: LinkFaults(loss=0.1)})
    with pytest.raises(UavTwinError, match="probability"):
        LinkFaults.parse("loss=1.5")
    f = FleetEmulator(Scenario(), n_uavs=3, link_faults=LinkFaults(loss=0.1))
    assert sorted(f.link_faults) == [0, 1, 2]
