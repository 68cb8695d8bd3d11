"""The executor through the front door (`uav-twin run` with the embedded twin's faults):
link loss (retries logged and counted, every mission up, the day completes), a link unplugged
and picked up again without a re-upload, and a battery fault: reported, or re-planned (--replan)."""

from __future__ import annotations

import json
import subprocess

import pytest

from support import free_base_port, run_argv
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.plan import load_plan
from uav_twin.missions.summary import day_epoch_ns
from uav_twin.tools.replay import comparable, replay_log


def run_cli(tmp_path, sched, *flags, p_min=0.3, timeout=90):
    plan = tmp_path / "p.json"
    demo_plan(sched, spread_m=40.0, **{"service.p_min": p_min}).save(plan)
    out = tmp_path / "day.mcap"
    proc = subprocess.run(
        run_argv(plan, out, "--base-port", str(free_base_port(len(sched[0]))), *flags),
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    summary = json.loads((tmp_path / "summary.json").read_text()) if proc.returncode in (0, 1, 3) else None
    return proc, out, summary


SCHED3 = [[1, 0, 2], [0, 1, 2], [1, 1, 0], [0, 0, 0]]  # 3 UAVs, 4 h (night: no harvest)
#: uav1's link silent for 20 s from the start, past a 3 s upload deadline
SILENT_PAST_DEADLINE = ("--speed", "max", "--unplug", "1@00:00=20", "--protocol-timeout", "0.2")
SILENT_PAST_DEADLINE += ("--upload-deadline", "3")


def test_twenty_percent_loss_both_ways_day_completes_and_retries_are_logged(tmp_path):
    proc, out, summary = run_cli(
        tmp_path, SCHED3, "--speed", "max", "--loss", "0.2", "--fault-seed", "3", "--protocol-timeout", "0.3"
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    run, tot = summary["run"], summary["totals"]
    assert tot["schedule_followed"] and tot["items_missed"] == 0 and tot["hours_observed"] == 4
    assert run["faults"]["link"]["loss"] == 0.2
    assert run["retries"]["total"] > 0  # 20 % loss both ways: the mission protocol had to retry
    assert run["missions_lost"] == 0
    assert run["link_lost"]["tx_lost"] > 0 and run["link_lost"]["rx_lost"] > 0  # both ways
    assert run["mavlink_lost"] == 0  # what passed the faulty link all reached the log
    rep = replay_log(out)
    assert rep.topics.get("/executor/retries") == run["retries"]["total"]
    assert sum("retry:" in e[2] for e in rep.events) == run["retries"]["total"]
    assert any("missions uploaded and verified" in e[2] for e in rep.events)
    assert "protocol retries" in proc.stdout


def test_a_vehicle_that_cannot_be_uploaded_is_left_on_the_ground_and_the_rest_fly(tmp_path):
    """uav1's link is silent past its upload deadline: it is reported and left on the ground, the others
    fly their day, the summary names the hours that lost service by it, exit status 3 (not 2)."""
    flags = SILENT_PAST_DEADLINE
    proc, out, summary = run_cli(tmp_path, SCHED3, *flags)
    assert proc.returncode == 3, proc.stderr[-2000:]
    assert "uav1: left on the ground: mission not uploaded" in proc.stderr
    (fail,) = summary["run"]["vehicle_failures"]
    assert fail["uav"] == 1 and "mission not uploaded" in fail["reason"]
    assert 1 in fail["hours_lost"]  # hour 1: uav1 was its only server
    uavs = summary["uavs"]
    assert all(uavs[i]["items_reached"] == uavs[i]["items"] > 0 for i in (0, 2))
    assert uavs[1]["items_reached"] == 0
    rep = replay_log(out)
    assert comparable(rep.summary) == comparable(summary)


def test_replan_flies_the_day_around_a_vehicle_left_on_the_ground(tmp_path):
    """Two of four UAVs serve every hour; uav1 cannot be uploaded.  Without --replan uav0 serves alone
    and the service floor fails; with --replan the rest of the day is planned without uav1 (the two
    spares take turns) and every hour holds."""
    sched = [[1, 1, 0, 0]] * 4
    flags = SILENT_PAST_DEADLINE
    runs = {}
    for name, extra in (("plain", ()), ("replan", ("--replan",))):
        d = tmp_path / name
        d.mkdir()
        proc, _out, summary = run_cli(d, sched, *flags, *extra)
        assert proc.returncode == 3, proc.stderr[-2000:]  # a vehicle failed, in both
        runs[name] = summary
    plain, replan = runs["plain"], runs["replan"]
    assert plain["run"]["vehicle_failures"][0]["hours_lost"] and plain["totals"]["service_ok_hours"] < 4
    (rp,) = replan["deviation"]["replans"]
    assert 1 not in rp["uavs_uploaded"] and {2, 3} & set(rp["uavs_uploaded"])
    assert all(row[1] == 0 for row in rp["schedule"])  # uav1 stays on the ground
    assert replan["run"]["vehicle_failures"][0]["hours_lost"] == []
    assert replan["totals"]["service_ok_hours"] == 4
    assert replan["totals"]["objective"] > plain["totals"]["objective"]


def test_a_link_silent_for_a_while_recovers_by_restarting_the_upload(tmp_path):
    """uav1's link drops every datagram for 4 s from the start: its upload runs out of step retries,
    is begun again after a backoff and completes when the link is back; the whole day is flown."""
    flags = ("--speed", "max", "--unplug", "1@00:00=4", "--protocol-timeout", "0.2")
    proc, _out, summary = run_cli(tmp_path, SCHED3, *flags)
    assert proc.returncode == 0, proc.stderr[-2000:]
    run, tot = summary["run"], summary["totals"]
    assert run["restarts"]["per_uav"][1] >= 1 and run["restarts"]["per_uav"][0] == 0
    assert run["vehicle_failures"] == [] and run["missions_lost"] == 0
    assert tot["schedule_followed"] and tot["items_missed"] == 0
    assert "mission upload repeated from the start" in proc.stderr or run["retries"]["per_uav"][1] > 0
    link = run["links"][0]
    assert link["rtt_ms"] is not None and link["step_timeout_s"] <= 0.2 and link["steps"] > 0


def test_a_vehicle_that_never_answers_is_reported_while_the_others_fly(tmp_path):
    """uav2's link loses every datagram: it never sends a HEARTBEAT; the other two fly, exit 3."""
    flags = ("--speed", "max", "--loss", "1.0", "--faulty-uavs", "2", "--timeout", "3")
    proc, _out, summary = run_cli(tmp_path, SCHED3, *flags)
    assert proc.returncode == 3, proc.stderr[-2000:]
    assert "uav2: left on the ground: never answered" in proc.stderr
    assert [f["uav"] for f in summary["run"]["vehicle_failures"]] == [2]
    uavs = summary["uavs"]
    assert all(uavs[i]["items_reached"] == uavs[i]["items"] > 0 for i in (0, 1))


def test_unplugged_link_is_reported_and_picked_up_without_reupload(tmp_path):
    proc, out, summary = run_cli(tmp_path, SCHED3, "--speed", "1800", "--unplug", "1@01:00=4")
    assert proc.returncode == 0, proc.stderr[-2000:]
    run = summary["run"]
    assert [s["uav"] for s in run["silences"]] == [1]
    sil = run["silences"][0]
    assert sil["holds_mission"] is True and sil["silent_wall_s"] >= 4.0
    assert run["missions_uploaded"] == 0 and run["missions_lost"] == 0
    assert "uav1: silent for 3 s" in proc.stderr
    rep = replay_log(out)
    ev = [e[2] for e in rep.events]
    assert any("uav1: link unplugged for 4 s" in e for e in ev)
    assert any("uav1: back, holds its mission" in e and "not re-uploaded" in e for e in ev), ev[-10:]
    assert rep.topics.get("/uav1/mavlink/MISSION_ACK", 0) == 1  # the first upload's only
    # 4 s wall at 1800x is 2 h simulated: the hour ends it was silent across are not observed, not failed
    assert summary["totals"]["uav_hours_unobserved"] >= 1 and summary["uavs"][1]["hours_unobserved"] >= 1
    assert summary["totals"]["schedule_followed"]


REPLAN = [[1, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]  # uav0 serves 2 h: with half a battery it cannot


@pytest.mark.parametrize("replan", [False, True])
def test_battery_fault_is_reported_or_replanned(tmp_path, replan):
    flags = ["--speed", "max", "--fault", "uav=0,at=00:30,battery=0.5"] + (["--replan"] if replan else [])
    proc, _out, summary = run_cli(tmp_path, REPLAN, *flags)
    dev = summary["deviation"]
    first = dev["forecasts"][0]
    assert first["state_at_hour"] == 1 and "uav0 capacity now 300 Wh" in first["trigger"]
    assert "uav0's battery runs empty in hour 1" in first["breaks"]
    assert "runs empty in hour 1" in proc.stderr  # reported, which constraint and when
    assert dev["planned"]["served_users"] == 160.0
    if not replan:
        assert proc.returncode == 1  # uav0 ran empty and landed: not flown as planned
        assert not dev["replans"] and not first["replanned"]
        assert summary["uavs"][0]["battery_end_wh"] == 0.0
        return
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert first["replanned"] and first["replan_breaks"] is None
    rp = dev["replans"][0]
    assert rp["from_hour"] == 1 and 0 in rp["uavs_uploaded"]
    assert all(row[0] == 0 for row in rp["schedule"][:1])  # uav0 no longer serves in hour 1
    assert summary["run"]["missions_uploaded"] == len(rp["uavs_uploaded"])
    assert summary["totals"]["schedule_followed"] and summary["totals"]["items_missed"] == 0
    assert summary["uavs"][0]["battery_end_wh"] > 0.0  # it never ran empty
    assert summary["totals"]["served_users"] >= 160.0  # the day's service kept (or more)
    assert "re-planned:" in proc.stdout


LATE_REPLAN = [
    [1, 0, 0],
    [0, 0, 0],
    [1, 0, 0],
    [1, 1, 0],
    [1, 0, 1],
    [0, 0, 0],
]  # uav0 serves at 00:00 and 02:00-05:00


def test_items_reached_after_a_replan_name_the_item_of_the_day(tmp_path):
    """A re-plan mid-day sends a mission that starts later in the day: the vehicle's item numbers count
    from there, and each reached item is logged as the day's item it is (its hour, never an earlier one)."""
    flags = ["--speed", "max", "--fault", "uav=0,at=02:30,battery=0.4", "--replan"]
    proc, out, summary = run_cli(tmp_path, LATE_REPLAN, *flags)
    assert proc.returncode in (0, 1), proc.stderr[-2000:]
    rp = summary["deviation"]["replans"]
    assert rp and rp[0]["from_hour"] >= 3 and 0 in rp[0]["uavs_uploaded"]
    reached = []
    for ch, t_ns, data in _records(out):
        if ch == "/events":
            text = json.loads(data)["message"]
            if text.startswith("uav0: reached item"):
                hour = int(text.split("(hour ", 1)[1].split(",", 1)[0])
                reached.append((t_ns, hour))
    day0 = day_epoch_ns(load_plan(tmp_path / "p.json"))  # the plan's hour 0: 00:00 at the site
    # (a MISSION_ITEM_REACHED carries no time: it is stamped with the vehicle's latest sample, which the
    # twin sends every 10 s simulated)
    late = [(round((t - day0) / 3.6e12, 3), h) for t, h in reached if h > (t - day0 + 60e9) / 3.6e12]
    early = [(round((t - day0) / 3.6e12, 3), h) for t, h in reached if (t - day0) / 3.6e12 >= h + 2]
    assert reached and not late and not early, (late, early)  # reached in its own hour (or the next)


def _records(path):
    from uav_twin.missions.mcaplog import LogReader

    r = LogReader(path)
    for cid, t_ns, data in r.records():
        yield r.channels[cid][0], t_ns, data
