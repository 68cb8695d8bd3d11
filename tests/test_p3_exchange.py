"""Pairwise exchange (policies.exchange): never worse, the hourly counts kept, spilled harvest
stored, the candidates' gains are the evaluator's, the end target kept, the CLI flag."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from uav_twin.cli import main
from uav_twin.policies.common import make_problem, synthetic_mapping
from uav_twin.policies.exchange import exchange_schedule
from uav_twin.policies.exchange.search import _apply, _suffix_energy
from uav_twin.policies.greedy import greedy_schedule
from uav_twin.policies.p3.day import base_day, greedy_base
from uav_twin.policies.planners import default_mapping
from uav_twin.twin.model.physics import CHARGE, GROUND, SERVE
from uav_twin.twin.model.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
PROFILE = (0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0)  # 1 server by day


def _problem(n: int, c: float = 0.5, start=None):
    s = Scenario().override(**{"fleet.n_uavs": n, "service.c_energy": c})
    p = make_problem(s, synthetic_mapping(n, PROFILE))
    return p if start is None else p.starting_from(start)


def _member(k: int):
    """Held-out member ``k`` of bench/bench_generalist.py: its problem and its record."""
    member = json.loads((ROOT / "bench" / "generalist_heldout.json").read_text())["members"][k]
    s0 = Scenario.from_dict(member["scenario"])
    return make_problem(s0, default_mapping(24)[0]).starting_from(member["start_wh"]), member


def _counts(s: np.ndarray) -> np.ndarray:
    return np.stack([(s == lv).sum(axis=1) for lv in (GROUND, SERVE, CHARGE)], axis=1)


def test_the_spilled_harvest_of_a_held_out_member_is_stored():
    """Held-out member 2 of the generalist bench (15 UAVs, C = 0.47): greedy's day has the right
    counts, but batteries that fill while charging spill harvest.  The exchange stores it: more
    harvest, at least 4 % more objective, every hour's counts as they were."""
    p, member = _member(2)
    s = base_day(p, greedy_base(p), "floor", "battery")
    ev = p.evaluate(s)
    assert ev.feasible
    res = exchange_schedule(p, s)
    after = p.evaluate(res.schedule)
    assert after.feasible and res.moves >= 5
    assert res.objective > 1.04 * ev.objective
    assert after.harvest_wh.sum() > ev.harvest_wh.sum() + 100.0
    assert (_counts(res.schedule) == _counts(s)).all()
    assert res.objective == after.objective and res.start_objective == ev.objective
    assert res.objective <= member["exact"] + 1e-6


def test_never_worse_and_counts_kept_on_greedy_days():
    rng = np.random.default_rng(3)
    for n in (3, 5, 8):
        cap = Scenario().battery.capacity_wh
        p = _problem(n, start=rng.uniform(0.5, 1.0, n) * cap)
        for s in (greedy_schedule(p), base_day(p, greedy_base(p, 1), "floor", "battery")):
            ev = p.evaluate(s)
            if not ev.feasible:
                continue
            res = exchange_schedule(p, s)
            assert p.evaluate(res.schedule).feasible
            assert res.objective >= ev.objective - 1e-9
            assert (_counts(res.schedule) == _counts(s)).all()


def test_candidate_gains_are_the_evaluators():
    """Each candidate's gain (Wh of harvest - consumption) times C is the evaluator's change."""
    p, _ = _member(17)
    s = base_day(p, greedy_base(p), "floor", "battery")
    ev = p.evaluate(s)
    assert ev.feasible
    rng = np.random.default_rng(0)
    checked = 0
    for t1 in (0, 6, 9, 15):
        i, j, t2, gain, feas = _suffix_energy(p, s, t1, ev.battery_start_wh[t1])
        for q in rng.choice(len(gain), 12, replace=False):
            s2 = _apply(s, int(i[q]), int(j[q]), t1, int(t2[q]))
            ev2 = p.evaluate(s2)
            same = (s2 == s).all()
            assert feas[q] == (ev2.feasible and not same), (t1, q)
            if ev2.feasible:
                assert np.isclose(ev2.objective - ev.objective, p.c_energy * gain[q], atol=1e-6)
                checked += 1
    assert checked > 10


def test_no_energy_weight_or_an_infeasible_day_comes_back_unchanged():
    p = _problem(3, c=0.0)
    s = greedy_schedule(p)
    res = exchange_schedule(p, s)
    assert res.moves == 0 and (res.schedule == s).all()
    bad = np.zeros((24, 3), dtype=np.int64)  # nobody serves: C3.2 broken
    res = exchange_schedule(_problem(3), bad)
    assert res.moves == 0 and res.objective == -np.inf and (res.schedule == bad).all()


def test_a_steady_days_end_target_is_kept():
    p0 = _problem(4, c=0.4)
    s = greedy_schedule(p0)
    start = p0.evaluate(s).battery_end_wh[-1]
    p = p0.steady_from(np.minimum(start, p0.initial_wh))
    if not p.evaluate(s).feasible:  # the target is the start: greedy's own day reaches it
        s = greedy_schedule(p)
    ev = p.evaluate(s)
    res = exchange_schedule(p, s)
    assert p.evaluate(res.schedule).feasible == ev.feasible
    assert res.objective >= (ev.objective if ev.feasible else -np.inf)


def test_plan_exchange_flag(tmp_path, capsys):
    out_a, out_b = tmp_path / "a.json", tmp_path / "b.json"
    base = ["plan", "--policy", "greedy"]
    assert main([*base, "--out", str(out_a)]) == 0
    assert main([*base, "--exchange", "--out", str(out_b)]) == 0
    a, b = json.loads(out_a.read_text()), json.loads(out_b.read_text())
    assert "exchange_moves" not in a["generator"]
    gen = b["generator"]
    assert gen["exchange_moves"] >= 0 and gen["exchange_gain"] >= 0
    gain = gen["objective"] - a["generator"]["objective"]  # the hourly model's, as the exchange's
    assert np.isclose(gain, gen["exchange_gain"], atol=1e-3)


def test_with_flown_every_move_is_one_the_training_env_flies_as_it_is():
    """A training env's repair changes some exchanged days (its landing margin); with ``flown``
    the exchange keeps only days the env flies unchanged, and still gains."""
    from uav_twin.policies.actor.plan import ddpg_schedule
    from uav_twin.policies.actor.warm import flown_day
    from uav_twin.policies.planners import FAMILY_DDPG_MODEL

    p, _ = _member(3)
    s = flown_day(p, "floor", ddpg_schedule(p, FAMILY_DDPG_MODEL)[0])  # the generalist's day
    free = exchange_schedule(p, s)
    kept = exchange_schedule(p, s, flown=lambda d: flown_day(p, "floor", d))
    assert not (flown_day(p, "floor", free.schedule) == free.schedule).all()  # the env would change it
    assert (flown_day(p, "floor", kept.schedule) == kept.schedule).all()
    assert kept.objective > kept.start_objective + 5.0
    assert (_counts(kept.schedule) == _counts(s)).all()
