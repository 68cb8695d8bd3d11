"""The fortified-rollout planner (policies.rollout): moves, the never-worse guarantee, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uav_twin.cli import main
from uav_twin.policies.common import make_problem, synthetic_mapping
from uav_twin.policies.exact import solve_exact
from uav_twin.policies.greedy import greedy_schedule
from uav_twin.policies.planners import default_mapping, make_schedule
from uav_twin.policies.rollout import MOVES, greedy_base, joint_moves, rollout_schedule, sample_move
from uav_twin.twin.model.scenario import Scenario

PROFILE = (0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0)  # 1 server by day


def _problem(n: int = 4, c: float = 0.5):
    s = Scenario().override(**{"fleet.n_uavs": n, "service.c_energy": c})
    return make_problem(s, synthetic_mapping(n, PROFILE))


def test_joint_moves_counts_centre_first_and_no_duplicates():
    c = np.array([0, 1, 2, 2])
    m = joint_moves(c)
    assert (m[0] == c).all()
    assert len(m) == 1 + 2 * 4 + 4 * 6  # no level holds 3 UAVs: no block moves
    assert len(np.unique(m, axis=0)) == len(m)
    assert ((m != c).sum(axis=1) <= 2).all()
    five = np.full(5, 2)
    b = joint_moves(five, ("block",))
    # k = 3, 4 (fullest or emptiest: distinct), k = 5 (the same block) to each of 2 levels
    assert len(b) == 1 + 2 * (2 + 2 + 1)
    assert set(np.unique((b[1:] != 2).sum(axis=1))) == {3, 4, 5}
    assert len(joint_moves(five, ("single",))) == 1 + 10
    with pytest.raises(ValueError, match="moves must be among"):
        joint_moves(c, ("triple",))


def test_sample_move_draws_every_kind_of_joint_move():
    """Each draw is one of joint_moves' candidates other than the centre; all three kinds occur."""
    rng = np.random.default_rng(0)
    for n in (2, 5, 9):
        center = rng.integers(0, 3, size=n)
        listed = {tuple(c) for c in joint_moves(center)[1:]}
        kinds = set()
        for _ in range(300):
            m = sample_move(center, rng)
            assert tuple(m) in listed
            k = int((m != center).sum())
            kinds.add("single" if k == 1 else "pair" if k == 2 else "block")
        blocks = np.bincount(center, minlength=3).max() >= 3
        expect = {"single", "pair", "block"} if blocks else {"single", "pair"}
        assert kinds == expect, (n, kinds)
    assert set(map(tuple, (sample_move(np.array([1]), rng) for _ in range(50)))) == {(0,), (2,)}


def test_rollout_never_worse_than_greedy_feasible_and_below_the_bound():
    p = _problem()
    g = p.evaluate(greedy_schedule(p)).objective
    r = rollout_schedule(p)
    ev = p.evaluate(r.schedule)
    assert ev.feasible and r.feasible and r.schedule.shape == (24, 4)
    assert r.base_objective == pytest.approx(g)
    assert r.objective >= g - 1e-6 and r.objective == pytest.approx(ev.objective)
    assert all(b >= a - 1e-6 for a, b in zip([g, *r.history], r.history, strict=False))  # fortified
    ex = solve_exact(p, bin_wh=2.0, time_limit=60)
    assert r.objective <= ex.bound + 1e-6
    assert r.objective > g + 1.0  # greedy leaves something on this day; rollout finds some of it


def test_rollout_repairs_an_infeasible_base_and_moves_matter():
    p = _problem()
    land = lambda b: np.zeros(b.e.shape, dtype=np.int64)  # noqa: E731  (the repair adds the floor)
    r = rollout_schedule(p, base=land, passes=3)
    assert p.evaluate(r.schedule).feasible and r.objective > r.base_objective + 1.0
    raw = rollout_schedule(p, base=land, passes=2, repair="none")  # unrepaired: the base day breaks C3.2
    assert raw.base_objective == -np.inf and p.evaluate(raw.schedule).feasible  # the lookahead finds one
    assert raw.info()["base_objective"] is None and np.isfinite(raw.objective)
    single = rollout_schedule(p, moves=("single",), passes=1)
    assert single.candidates < rollout_schedule(p, passes=1).candidates
    with pytest.raises(ValueError, match="passes"):
        rollout_schedule(p, passes=0)


def test_planner_interface_rollout_keeps_the_best_start():
    s = Scenario().override(**{"fleet.n_uavs": 4, "service.c_energy": 0.5})
    m = synthetic_mapping(4, PROFILE)
    _, info = make_schedule("rollout", s, m, starts=(0, 1))
    assert info["feasible"] and info["starts"] == [0, 1]
    assert info["objective"] == pytest.approx(max(info["start_objectives"]))
    p = make_problem(s, m)
    one = rollout_schedule(p, base=greedy_base(p, 1))
    assert info["start_objectives"][1] == pytest.approx(one.objective)
    from uav_twin.twin.model.errors import UavTwinError

    with pytest.raises(UavTwinError, match="starts"):
        make_schedule("rollout", s, m, starts=(-1,))


def test_ddpg_refine_improves_the_shipped_actor_day():
    _, plain = make_schedule("ddpg", Scenario(), default_mapping(17)[0])
    _, info = make_schedule("ddpg", Scenario(), default_mapping(17)[0], refine=True)
    assert info["feasible"] and info["actor_objective"] == pytest.approx(plain["objective"])
    assert info["objective"] > plain["objective"] + 1.0
    assert info["passes"] >= 1 and info["candidates_per_hour"] > 100


def _strict(s: str):
    def bad(c):
        raise ValueError(f"non-finite JSON constant {c}")

    return json.loads(s, parse_constant=bad)


def test_plan_cli_rollout_writes_strict_json_and_refine_is_ddpg_only(tmp_path, capsys):
    out = tmp_path / "plan.json"
    rc = main(["plan", "--policy", "rollout", "--uavs", "16", "--out", str(out)])
    cap = capsys.readouterr()
    msg = cap.out
    assert rc == 0 and "plan rollout: N = 16" in msg and "violations 0/0" in msg
    assert "rollout: greedy +0, pass 1: " in cap.err and "rollout: greedy +2, pass " in cap.err  # progress
    gen = _strict(out.read_text())["generator"]
    assert gen["policy"] == "rollout" and (gen["base_objective"] is None or gen["base_objective"] > 0)
    assert gen["best_start"] in gen["starts"]
    rc = main(["plan", "--policy", "greedy", "--refine", "--out", str(tmp_path / "g.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--refine: only used with --policy ddpg" in err and "\n" not in err
    assert not (tmp_path / "g.json").exists()
    assert MOVES == ("single", "pair", "block")


def test_quality_figure_from_bench_rows(tmp_path, capsys):
    from uav_twin.tools.p3_figures import main as figures

    rows = [
        {"N": 16, "C": c, "drag": True, "exact": 100.0, "greedy": 92.0, "ddpg": None, "rollout": 99.0}
        for c in (0.05, 0.5)
    ]
    js = tmp_path / "bench.json"
    js.write_text(json.dumps(rows))
    assert figures(["--out", str(tmp_path / "f"), "--bench", str(js)]) == 0
    png = tmp_path / "f" / "p3_quality.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    bad = tmp_path / "bad.json"
    bad.write_text('{"N": 16}')
    assert figures(["--out", str(tmp_path / "g"), "--bench", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "expected the list of quality rows" in err and "\n" not in err and not (tmp_path / "g").exists()
