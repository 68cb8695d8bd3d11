"""Multi-day plans: the scenario and mapping over K days, the sun moving on with the date, the exact
planner's end target, the chain of days (``plan --days K``) and K days flown on end in the twin."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from support import run_argv, uav_twin_argv
from uav_twin.cli import main
from uav_twin.missions.plan import load_plan
from uav_twin.policies.common.problem import day_scenario, make_problem
from uav_twin.policies.common.synthetic import synthetic_mapping
from uav_twin.policies.exact import solve_exact
from uav_twin.policies.planners import default_mapping
from uav_twin.twin.model import physics
from uav_twin.twin.model.errors import ScenarioError
from uav_twin.twin.model.evaluate import steady_state_problems
from uav_twin.twin.model.scenario import Scenario

NIGHT = (1, 1, 1, 1) + (0,) * 20  # one UAV serves in each of hours 0-3


def test_over_days_repeats_each_day_and_refuses_bad_k():
    s = Scenario().override(**{"solar.cloud_factor": (0.5,) * 24})
    w = s.over_days(3)
    assert w.fleet.n_hours == 72 and w.n_days == 3
    assert w.users.per_hour == s.users.per_hour * 3 and w.solar.cloud_factor == (0.5,) * 72
    assert w.over_days(3) is w
    for bad in (0, 32):
        with pytest.raises(ScenarioError, match="--days"):
            s.over_days(bad)
    half = s.override(**{"fleet.n_hours": 12, "users.per_hour": (1,) * 12, "solar.cloud_factor": ()})
    with pytest.raises(ScenarioError, match=r"fleet\.n_hours = 24"):
        half.over_days(2)


def test_each_day_is_the_one_day_problem_of_its_date():
    """Day d of a K-day instance equals the one-day instance built for that date: with the paper's
    sun every day is the same, with pvlib's clear sky the sun moves on with the date."""
    mapping, _ = default_mapping(17)
    for model in ("paper", "clearsky"):
        s = Scenario().override(**{"solar.model": model, "site.date": "2026-03-18"}).over_days(3)
        week = make_problem(s, mapping)
        for d in (0, 2):
            alone = make_problem(day_scenario(s, d), mapping)
            day = week.day(d)
            assert day.scenario.site.date == f"2026-03-{18 + d}"
            for f in ("used_wh", "harvest_wh", "peak_wh", "low_wh"):
                np.testing.assert_allclose(getattr(day.table, f), getattr(alone.table, f), atol=1e-6)
        h0, h2 = week.day(0).table.harvest_wh, week.day(2).table.harvest_wh
        if model == "paper":
            np.testing.assert_allclose(h0, h2, atol=1e-9)
        else:  # in March the days lengthen fast: day 2 harvests more
            assert h2.sum() > h0.sum() + 1.0
        need = 0.5 * float(physics.harvest_power(s, np.linspace(0.0, 24.0, 97)).max())
        t_on, t_off = physics.charge_window(s, need, 12)
        t_on2, t_off2 = physics.charge_window(s, need, 60)
        assert 48.0 < t_on2 < t_off2 < 72.0  # the window of the hour's own day
        assert abs(t_on2 - 48.0 - t_on) < 0.5 and abs(t_off2 - 48.0 - t_off) < 0.5
        if model == "paper":
            assert (t_on2, t_off2) == pytest.approx((t_on + 48.0, t_off + 48.0))


def test_exact_end_target_is_met_or_refused():
    s = Scenario().override(**{"fleet.n_uavs": 2})
    prob = make_problem(s, synthetic_mapping(4, NIGHT)).starting_from([600.0, 590.0])
    target = np.array([500.0, 450.0])
    res = solve_exact(prob, bin_wh=5.0, end_target_wh=target)
    assert res.schedule is not None
    ev = prob.evaluate(res.schedule)
    assert (res.schedule[-1] == physics.GROUND).all()
    assert not steady_state_problems(target, ev.battery_end_wh[-1], res.schedule[-1])
    free = solve_exact(prob, bin_wh=5.0)
    assert free.objective >= res.objective - 1e-6  # a constraint never helps
    # full batteries at midnight are out of reach: the last hour lands, which costs energy
    assert solve_exact(prob, bin_wh=5.0, end_target_wh=[600.0, 600.0]).schedule is None


def _night_week(tmp_path, days: int, *flags: str):
    mp = tmp_path / "night.json"
    synthetic_mapping(4, NIGHT).save(mp)
    out = tmp_path / f"days{days}.json"
    argv = ["plan", "--uavs", "2", "--bin-wh", "5", "--mapping", str(mp), "--days", str(days), *flags]
    assert main([*argv, "--out", str(out)]) == 0
    return load_plan(out)


def test_plan_days_periodic_chain_repeats(tmp_path, capsys):
    plan = _night_week(tmp_path, 3, "--periodic")
    assert plan.n_hours == 72 and plan.periodic
    days = plan.generator["days"]
    assert [d["day"] for d in days] == [0, 1, 2] and days[0]["kind"] == "steady"
    ev = plan.evaluate()
    assert ev.feasible
    for d, rec in enumerate(days):  # each day starts where the previous one ended
        if d:
            np.testing.assert_allclose(rec["start_wh"], days[d - 1]["end_wh"], atol=1e-6)
        assert rec["target_met"]
    # the whole plan ends at least as full as it starts: it can be flown again
    assert not steady_state_problems(plan.start_batteries(), ev.battery_end_wh[-1], plan.schedule_array()[-1])
    err = capsys.readouterr().err
    assert "day 3/3" in err


def test_plan_days_bad_input_one_line(tmp_path, capsys):
    for flags, needle in (
        (["--days", "0"], "--days: expected 1..31"),
        (["--days", "2", "--policy", "ddpg"], "ddpg actor plans one 24-hour day"),
    ):
        assert main(["plan", *flags, "--out", str(tmp_path / "x.json")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "x.json").exists()


def test_two_days_flown_on_end_and_replayed(tmp_path):
    """One run, one MCAP, the twin's clock across midnight; the summary per day and its replay."""
    plan = _night_week(tmp_path, 2, "--periodic")
    out = tmp_path / "run" / "two.mcap"
    argv = run_argv(tmp_path / "days2.json", out, "--speed", "max")
    r = subprocess.run(argv, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    live = json.loads((out.parent / "summary.json").read_text())
    assert [d["date"] for d in live["days"]] == ["2026-06-21", "2026-06-22"]
    pred = plan.evaluate().battery_end_wh
    for d in live["days"]:
        assert d["service_ok_hours"] == d["sustainable_hours"] == 24
        np.testing.assert_allclose(d["battery_wh"], pred[24 * d["day"] + 23], atol=6.0)  # 1 % of 600 Wh
    assert all(u["items_reached"] == u["items"] for u in live["uavs"])
    rep = subprocess.run(
        uav_twin_argv("replay", str(out), "--out", str(tmp_path / "rep"), "--no-plots", "--quiet"),
        capture_output=True,
        text=True,
    )
    assert rep.returncode == 0, rep.stderr
    again = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert again["days"] == live["days"] and again["totals"] == live["totals"]


def test_time_of_day_waits_cross_midnight(tmp_path):
    """ArduPilot waits for a time of day: the window 22:00-27:00 crosses midnight and every item is
    reached on its day, at its planned instant."""
    _night_week(tmp_path, 2, "--periodic")
    out = tmp_path / "ap" / "w.mcap"
    flags = ("--speed", "max", "--twin-autopilot", "ardupilot", "--hours", "22-27")
    r = subprocess.run(run_argv(tmp_path / "days2.json", out, *flags), capture_output=True, text=True)
    assert r.returncode in (0, 1), r.stderr[-2000:]
    s = json.loads((out.parent / "summary.json").read_text())
    timing = [t for u in s["uavs"] for t in u["timing"]]
    assert all(u["items_reached"] == u["items"] for u in s["uavs"])
    assert any(t[1] == 24 for t in timing)  # items of 00:00 on day 2
    assert all(abs(t[3] - t[2]) < 2.0 for t in timing if t[1] >= 24), timing


def test_random_start_batteries_are_drawn_per_day_and_seeded():
    from uav_twin.policies.p3.env import RANDOM_START, P3Batch

    prob = make_problem(Scenario().override(**{"fleet.n_uavs": 3}), synthetic_mapping(3, NIGHT))
    a, b = P3Batch(prob, 4, start="random", seed=7), P3Batch(prob, 4, start="random", seed=7)
    cap = prob.table.capacity_wh
    first = a.e.copy()
    np.testing.assert_array_equal(first, b.e)  # seeded
    assert (first >= RANDOM_START[0] * cap).all() and (first <= RANDOM_START[1] * cap).all()
    assert len(np.unique(first)) == first.size  # each day and UAV its own
    a.reset()
    assert not np.array_equal(a.e, first)  # a new draw every day
    fixed = P3Batch(prob, 2)
    np.testing.assert_array_equal(fixed.e, np.full((2, 3), prob.initial_wh))
    with pytest.raises(ValueError, match="start must be one of"):
        P3Batch(prob, 1, start="full")


def test_actor_trained_on_random_starts_plans_a_steady_state(tmp_path):
    """A (tiny, seeded) model trained with start_battery = random: plan --policy ddpg --periodic runs
    its day to a fixed point and writes a steady-state plan."""
    mp = tmp_path / "night.json"
    synthetic_mapping(4, NIGHT).save(mp)
    out = tmp_path / "model"
    args = ["train", "--mapping", str(mp), "--uavs", "2", "--episodes", "32", "--n-envs", "8",
            "--gradient-steps", "1", "--learning-starts", "1", "--eval-every", "16", "--seed", "1",
            "--start-battery", "random", "--quiet", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["config"]["start_battery"] == "random"
    plan_path = tmp_path / "plan.json"
    rc = main(["plan", "--policy", "ddpg", "--periodic", "--model", str(out), "--mapping", str(mp),
               "--uavs", "2", "--out", str(plan_path)])  # fmt: skip
    assert rc == 0
    plan = load_plan(plan_path)
    assert plan.periodic and plan.generator["policy"] == "ddpg"
    ev = plan.evaluate()
    sched = plan.schedule_array()
    assert not steady_state_problems(plan.start_batteries(), ev.battery_end_wh[-1], sched[-1])
