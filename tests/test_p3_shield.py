"""The planning shield (policies.p3.shield): any actor's day stays feasible where a backup planner
is feasible from the start; a day the backups already finish passes unchanged; the shipped
generalist's plan of a held-out member it breaks without the shield."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from uav_twin.policies.common import make_problem
from uav_twin.policies.greedy import greedy_schedule
from uav_twin.policies.p3.day import base_day, base_flight, greedy_base
from uav_twin.policies.p3.env import P3Batch
from uav_twin.policies.p3.shield import backup_levels, finishes
from uav_twin.policies.planners import DEFAULT_MAPPING, FAMILY_DDPG_MODEL, default_mapping
from uav_twin.twin.model.physics import GROUND
from uav_twin.twin.model.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
needs_generalist = pytest.mark.skipif(
    not (FAMILY_DDPG_MODEL / "actor.pt").is_file() or not DEFAULT_MAPPING.is_file(),
    reason="no shipped generalist / mapping",
)


def _heldout(k: int) -> dict:
    """Held-out member ``k`` of bench/bench_generalist.py (its scenario and start batteries)."""
    return json.loads((ROOT / "bench" / "generalist_heldout.json").read_text())["members"][k]


def _member(k: int):
    """Held-out member ``k`` as a problem."""
    member = _heldout(k)
    s = Scenario.from_dict(member["scenario"])
    return make_problem(s, default_mapping(24)[0]).starting_from(member["start_wh"])


def _plan_argv(tmp_path: Path, k: int) -> list[str]:
    """``plan --policy ddpg --model family`` of held-out member ``k`` from its start batteries (its
    scenario and a summary of those batteries written under ``tmp_path``)."""
    member = _heldout(k)
    (tmp_path / "member.json").write_text(json.dumps(member["scenario"]))
    start = {"format": "uav-twin.summary/1", "uavs": [{"battery_end_wh": e} for e in member["start_wh"]]}
    (tmp_path / "start.json").write_text(json.dumps(start))
    argv = ["plan", "--policy", "ddpg", "--model", "family", "--scenario", str(tmp_path / "member.json")]
    return [*argv, "--start-from", str(tmp_path / "start.json")]


def _random_policy(seed: int):
    rng = np.random.default_rng(seed)

    def policy(b: P3Batch) -> np.ndarray:
        return rng.integers(0, 3, size=(b.n_envs, b.problem.n_uavs))

    return policy


def _feasible_from_start(p, rule) -> bool:
    e = p.initial_wh[None, :]
    prev = np.full_like(e, GROUND, dtype=np.int64)
    return bool(finishes(p, 0, prev, e, backup_levels(p, 0, prev, e, rule), rule)[0])


@pytest.mark.skipif(not DEFAULT_MAPPING.is_file(), reason="no shipped P2 mapping")
def test_random_actions_through_the_shield_fly_a_feasible_day():
    p = _member(15)  # greedy breaks its evening floor; the reserve backup does not
    assert not p.evaluate(greedy_schedule(p)).feasible
    assert _feasible_from_start(p, "reserve")
    broke = 0
    for seed in range(3):
        plain = base_day(p, _random_policy(seed), "floor", "index")
        broke += not p.evaluate(plain).feasible
        flight = base_flight(p, _random_policy(seed), "floor", "index", shield=True)
        assert p.evaluate(flight.levels[:, 0]).feasible, seed
        assert flight.shielded[:, 0].any()
    assert broke == 3  # the repair alone does not save these days


def test_a_day_the_backup_finishes_passes_unchanged():
    from uav_twin.policies.common import synthetic_mapping

    profile = (0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0)
    p = make_problem(Scenario().override(**{"fleet.n_uavs": 6}), synthetic_mapping(6, profile))
    greedy = greedy_schedule(p)
    assert p.evaluate(greedy).feasible
    flight = base_flight(p, greedy_base(p), "none", "index", shield=True)
    assert np.array_equal(flight.levels[:, 0], greedy) and not flight.shielded.any()


@needs_generalist
def test_the_generalist_plans_through_the_shield_where_its_days_break():
    from uav_twin.policies.actor.plan import ddpg_schedule

    p = _member(15)
    assert not p.evaluate(ddpg_schedule(p, FAMILY_DDPG_MODEL, repair="promote-rollout")[0]).feasible
    assert not p.evaluate(ddpg_schedule(p, FAMILY_DDPG_MODEL, repair="none")[0]).feasible
    sched, info = ddpg_schedule(p, FAMILY_DDPG_MODEL)
    assert p.evaluate(sched).feasible
    assert info["repaired_infeasible"] and info["shielded_hours"] and info["repair"] == "promote-rollout"


@needs_generalist
def test_plan_cli_says_where_the_shield_changed_the_day(tmp_path, capsys):
    from uav_twin.cli import main
    from uav_twin.missions.plan import load_plan

    out = tmp_path / "plan.json"
    assert main([*_plan_argv(tmp_path, 15), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "planned through the planning shield" in err
    plan = load_plan(out)
    assert plan.evaluate().feasible and plan.generator["shielded_hours"]
    assert f"{plan.generator['shielded_hours'][0]:02d}:00" in err


@needs_generalist
def test_noisy_days_through_the_shield_are_feasible_and_the_best_is_kept():
    from uav_twin.policies.actor.plan import ddpg_schedule, planning_actor, sample_rollouts

    p = _member(15)  # the actor's own day needs the shield here; so does every noisy one
    det, info = ddpg_schedule(p, FAMILY_DDPG_MODEL)
    sched, info = ddpg_schedule(p, FAMILY_DDPG_MODEL, samples=32)
    assert info["feasible_samples"] == 32 and info["deterministic_objective"] == p.evaluate(det).objective
    ev = p.evaluate(sched)
    assert ev.feasible and info["sample_kept"] and ev.objective > p.evaluate(det).objective
    act, meta = planning_actor(p, FAMILY_DDPG_MODEL)
    unshielded = sample_rollouts(p, act, samples=32, repair="floor", order=meta.config.order, shield=False)
    assert unshielded[2] < 32  # without the shield, noisy days break the evening floor


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--policy", "greedy", "--samples", "8"], "--samples: only used with --policy ddpg"),
        (["--policy", "ddpg", "--samples", "-1"], "--samples: expected K >= 0 noisy days, got -1"),
    ],
)
def test_plan_cli_samples_bad_input_is_one_line(argv, words, tmp_path, capsys):
    from uav_twin.cli import main

    out = tmp_path / "p.json"
    assert main(["plan", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "\n" not in err and not out.exists()


@needs_generalist
def test_plan_cli_samples_keeps_the_best_noisy_day(tmp_path, capsys):
    from uav_twin.cli import main
    from uav_twin.missions.plan import load_plan

    out = tmp_path / "plan.json"
    assert main([*_plan_argv(tmp_path, 17), "--samples", "32", "--out", str(out)]) == 0
    out_line = capsys.readouterr().out.splitlines()[-1]
    assert out_line.startswith("samples: 32 of 32 noisy days feasible, the best ")
    assert out_line.endswith(": kept the best")
    plan = load_plan(out)
    gen = plan.generator
    assert gen["samples"] == 32 and gen["sample_kept"]
    assert plan.evaluate().feasible and gen["objective"] > gen["deterministic_objective"]


@needs_generalist
def test_samples_then_exchange_is_never_below_the_exchange_alone():
    from uav_twin.policies.planners import make_schedule

    p = _member(2)  # the exchange gains more on the actor's own day than on the best noisy one
    kw = {"model": "family", "exchange": True}
    alone, _ = make_schedule("ddpg", p.scenario, None, problem=p, **kw)
    both, info = make_schedule("ddpg", p.scenario, None, problem=p, samples=32, **kw)
    assert "alternatives" not in info and info["exchange_of"] in ("planned day", "runner-up")
    assert p.evaluate(both).objective >= p.evaluate(alone).objective - 1e-9


@needs_generalist
def test_the_exchange_keeps_the_runner_up_where_it_improves_further():
    from uav_twin.policies.actor.plan import ddpg_schedule, planning_actor, sample_rollouts
    from uav_twin.policies.exchange import exchange_schedule
    from uav_twin.policies.planners import _exchange

    p = _member(2)
    own, _ = ddpg_schedule(p, FAMILY_DDPG_MODEL)
    act, meta = planning_actor(p, FAMILY_DDPG_MODEL)
    rough = sample_rollouts(p, act, samples=8, std=0.4, repair="floor", order=meta.config.order)[0]
    assert exchange_schedule(p, rough).objective < exchange_schedule(p, own).objective
    info: dict = {}
    best = _exchange(p, [rough, own], info)
    assert info["exchange_of"] == "runner-up"
    assert p.evaluate(best).objective == pytest.approx(exchange_schedule(p, own).objective)
