"""Scenario families: the family file, the conditioned observation, a generalist trained over a
family (domain randomisation) and the family check of ``plan --policy ddpg``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uav_twin.cli import main
from uav_twin.missions.plan import load_plan
from uav_twin.policies.common import make_problem, synthetic_mapping
from uav_twin.policies.family.features import Conditioner, obs_dim
from uav_twin.policies.family.spec import PARAMS, FamilyError, load_family
from uav_twin.twin.model.scenario import Scenario, save_scenario

PROFILE = (0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0)
TINY = """format = "uav-twin.family/1"
[range]
capacity_wh = [500, 700]
c_energy = [0.05, 0.3]
p_min = [0.8, 0.9]
n_uavs = [3, 4]
"""


def _write(tmp_path, text, name="fam.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_shipped_family_covers_the_documented_ranges():
    fam = load_family(None)
    want = {"capacity_wh": (400, 800), "weight_n": (40, 60), "eta_c": (0.15, 0.30), "panel_area": (0.8, 1.5),
            "start_share": (0.5, 1.0), "p_min": (0.75, 0.95), "n_uavs": (15, 24)}  # fmt: skip
    for name, (lo, hi) in want.items():
        a, b = fam.range(name)
        assert a <= lo and b >= hi, name
    assert fam.range("c_energy")[0] <= 0.05 and fam.range("c_energy")[1] >= 0.5
    assert fam.n_max == 24 and set(n for n, _, _ in fam.ranges) == set(PARAMS)


@pytest.mark.parametrize(
    ("line", "words"),
    [
        ("p_min = [0.9, 0.8]", ("range.p_min", "min 0.9 > max 0.8", "[0.8, 0.9]")),
        ("wingspan = [1, 2]", ("range.wingspan", "unknown parameter", "capacity_wh")),
        ("eta_c = [0.1, 1.5]", ("range.eta_c", "physical bounds", "narrow")),
        ("n_uavs = [3.5, 4]", ("range.n_uavs", "whole numbers")),
    ],
)
def test_bad_family_range_is_one_line_exit_2(tmp_path, capsys, line, words):
    bad = _write(tmp_path, f'format = "uav-twin.family/1"\n[range]\ncapacity_wh = [500, 700]\n{line}\n')
    with pytest.raises(FamilyError):
        load_family(bad)
    rc = main(["train", "--family", str(bad), "--episodes", "1", "--out", str(tmp_path / "m")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    assert not (tmp_path / "m" / "actor.pt").exists()


def test_draws_are_seeded_members_and_outside_names_the_parameter(tmp_path):
    fam = load_family(_write(tmp_path, TINY))
    a = [fam.draw(np.random.default_rng(5)) for _ in range(2)]
    assert a[0][0] == a[1][0] and np.array_equal(a[0][1], a[1][1])  # the same seed, the same member
    draws = [fam.draw(np.random.default_rng(k)) for k in range(12)]
    assert len({s.battery.capacity_wh for s, _ in draws}) == 12 and {s.fleet.n_uavs for s, _ in draws} == {
        3,
        4,
    }
    for s, e in draws:
        assert fam.outside(s, e) == []
    s, e = draws[0]
    assert fam.outside(s.override(**{"service.p_min": 0.99})) == ["service.p_min 0.99 outside 0.8-0.9"]
    assert fam.outside(s.override(**{"airframe.weight_n": 55.0})) == [
        "airframe.weight_n 55 != 49 (fixed in the family)"
    ]
    assert fam.outside(s, e * 0.5)[0].startswith("start batteries / capacity")  # the family starts full


def test_conditioned_observation_carries_the_scenario():
    fam = load_family(None)
    mp = synthetic_mapping(24, PROFILE)
    base = Scenario().override(
        **{"fleet.n_uavs": 16, "battery.capacity_wh": 600.0, "battery.initial_wh": 500.0}
    )
    p0 = make_problem(base, mp)
    plain = np.zeros((1, 2 * 16 + 1), dtype=np.float32)
    plain[0, :16] = 500.0 / 600.0
    plain[0, 32] = 10 / 24
    x0 = Conditioner(fam, p0)(plain)
    assert x0.shape == (1, obs_dim(24)) and x0.min() >= 0.0 and x0.max() <= 1.0
    assert x0[0, 2 * 24 : 2 * 24 + 16].sum() == 16 and x0[0, 2 * 24 + 16 : 3 * 24].sum() == 0  # present slots
    changes = {
        "service.c_energy": 0.3, "service.p_min": 0.9, "battery.capacity_wh": 700.0,
        "airframe.weight_n": 55.0, "solar.eta_c": 0.2, "solar.panel_area": 1.2,
    }  # fmt: skip
    for field, value in changes.items():
        p1 = make_problem(base.override(**{field: value}), mp)
        assert not np.array_equal(Conditioner(fam, p1)(plain), x0), field
    p2 = make_problem(base.override(**{"fleet.n_uavs": 17}), mp)
    plain2 = np.zeros((1, 2 * 17 + 1), dtype=np.float32)
    plain2[0, :17], plain2[0, 34] = 500.0 / 600.0, 10 / 24
    assert not np.array_equal(Conditioner(fam, p2)(plain2), x0)


def test_observation_marks_the_floor_slots_and_the_uavs_that_can_serve():
    from uav_twin.policies.p3.env import safe_end_wh
    from uav_twin.twin.model.physics import GROUND, SERVE

    fam = load_family(None)
    mp = synthetic_mapping(24, PROFILE)
    p = make_problem(Scenario().override(**{"fleet.n_uavs": 16, "service.p_min": 0.9}), mp)
    t = int(np.argmax(p.min_serving))
    floor = int(p.min_serving[t])
    assert floor > 0
    tab, cap = p.table, float(p.table.capacity_wh)
    need = float(safe_end_wh(tab, t, SERVE, p.n_hours))
    # the least start (Wh, from the ground) that ends a served hour at the safe end
    e_low = need + float(tab.used_wh[t, GROUND, SERVE]) - float(tab.harvest_wh[t, GROUND, SERVE])
    plain = np.zeros((1, 2 * 16 + 1), dtype=np.float32)
    plain[0, :8] = min(1.0, (e_low + 30.0) / cap)  # eight can serve this hour and land after it
    plain[0, 8:16] = (e_low - 30.0) / cap  # eight cannot
    plain[0, 32] = t / 24
    x = Conditioner(fam, p)(plain)[0]
    thermo, safe = x[-2 * 24 : -24], x[-24:]
    assert thermo.sum() == floor and thermo[:floor].all()
    assert safe[:8].all() and not safe[8:].any()


def test_family_env_keeps_gymnasium_api(tmp_path):
    from gymnasium.utils.env_checker import check_env

    from uav_twin.policies.family.env import FamilyEnv

    env = FamilyEnv(load_family(_write(tmp_path, TINY)), synthetic_mapping(4, PROFILE))
    check_env(env, skip_render_check=True)
    o1, i1 = env.reset(seed=3)
    o2, i2 = env.reset(seed=3)
    assert np.array_equal(o1, o2) and i1 == i2  # the seed draws the member
    ns = {env.reset(seed=k)[1]["n_uavs"] for k in range(10)}
    assert ns == {3, 4}


def _member_file(tmp_path, name, **fields):
    p = tmp_path / name
    save_scenario(Scenario().override(**fields), p)
    return p


def test_tiny_generalist_plans_two_scenarios_and_refuses_one_outside(tmp_path, capsys):
    fam = _write(tmp_path, TINY)
    mp = tmp_path / "m4.json"
    synthetic_mapping(4, PROFILE).save(mp)
    out = tmp_path / "gen"
    rc = main(["train", "--family", str(fam), "--mapping", str(mp), "--episodes", "16", "--n-envs", "4",
               "--net-arch", "32,32", "--batch-size", "32", "--gradient-steps", "1", "--learning-starts", "1",
               "--eval-every", "8", "--warm-start", "greedy", "--seed", "2", "--out", str(out)])  # fmt: skip
    assert rc == 0
    meta = json.loads((out / "meta.json").read_text())
    assert (
        meta["family"]["range"]["n_uavs"] == [3, 4]
        and meta["n_uavs"] == 4
        and meta["config"]["order"] == "battery"
    )
    fa = {"fleet.n_uavs": 3, "battery.capacity_wh": 550.0, "battery.initial_wh": 550.0}
    fb = {"fleet.n_uavs": 4, "battery.capacity_wh": 680.0, "battery.initial_wh": 680.0}
    a = _member_file(tmp_path, "a.toml", **fa)
    b = _member_file(tmp_path, "b.toml", **fb, **{"service.c_energy": 0.25, "service.p_min": 0.82})
    plans = []
    for sc, n in ((a, 3), (b, 4)):
        path = tmp_path / f"plan{n}.json"
        rc = main(["plan", "--policy", "ddpg", "--model", str(out), "--mapping", str(mp),
                   "--scenario", str(sc), "--out", str(path)])  # fmt: skip
        assert rc in (0, 1)  # 1: a 16-episode actor may break a constraint; the plan is complete
        plan = load_plan(path)
        assert plan.n_uavs == n and plan.generator["generalist"] is True
        assert np.asarray(plan.schedule).shape == (24, n)
        plans.append(plan)
    capsys.readouterr()
    c = _member_file(tmp_path, "c.toml", **{"fleet.n_uavs": 3, "service.p_min": 0.99})
    rc = main(["plan", "--policy", "ddpg", "--model", str(out), "--mapping", str(mp), "--scenario", str(c),
               "--out", str(tmp_path / "x.json")])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "service.p_min 0.99 outside 0.8-0.9" in err and "uav-twin train --family" in err
    assert not (tmp_path / "x.json").exists()


def test_workers_needs_a_family(tmp_path, capsys):
    assert main(["train", "--workers", "2", "--episodes", "1", "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--workers" in err and "--family" in err


def test_shipped_generalist_plans_inside_its_family_and_refuses_outside(tmp_path, capsys):
    from uav_twin.policies.actor.model import load_meta
    from uav_twin.policies.planners import DEFAULT_MAPPING, FAMILY_DDPG_MODEL

    if not (FAMILY_DDPG_MODEL / "actor.pt").is_file() or not DEFAULT_MAPPING.is_file():
        pytest.skip("no shipped generalist / mapping")
    meta = load_meta(FAMILY_DDPG_MODEL)
    assert meta.family is not None and meta.family["range"] == load_family(None).to_dict()["range"]
    fields = {"fleet.n_uavs": 20, "battery.capacity_wh": 700.0, "battery.initial_wh": 630.0}
    inside = _member_file(tmp_path, "in.toml", **fields, **{"service.c_energy": 0.3})
    out = tmp_path / "plan.json"
    rc = main(["plan", "--policy", "ddpg", "--model", "family", "--scenario", str(inside), "--out", str(out)])
    plan = load_plan(out)  # planned without training: rc 1 would be a plan that breaks a constraint
    assert rc == (0 if plan.evaluate().feasible else 1)
    assert (
        plan.n_uavs == 20
        and plan.generator["generalist"] is True
        and plan.generator["repair"] == meta.config.repair
    )
    capsys.readouterr()  # the default model (the paper's) refuses it and names the generalist
    assert (
        main(["plan", "--policy", "ddpg", "--scenario", str(inside), "--out", str(tmp_path / "y.json")]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()[-1]  # after the note on the spare UAVs
    assert "error:" in err and "trained for another scenario" in err and "'--model family'" in err
    outside = _member_file(tmp_path, "out.toml", **{"fleet.n_uavs": 20, "service.p_min": 0.99})
    rc = main(["plan", "--policy", "ddpg", "--model", "family", "--scenario", str(outside),
               "--out", str(tmp_path / "x.json")])  # fmt: skip
    lines = capsys.readouterr().err.strip().splitlines()
    err = lines[-1]
    assert rc == 2 and sum("error:" in line for line in lines) == 1
    assert "service.p_min 0.99 outside 0.75-0.95" in err and "uav-twin train --family" in err


def test_dagger_labels_the_states_the_actor_visits_with_greedy_through_the_repair(tmp_path):
    import torch as th

    from uav_twin.policies.actor.plan import rollout
    from uav_twin.policies.ddpg.agent import ClippedDDPG
    from uav_twin.policies.ddpg.config import DDPGConfig
    from uav_twin.policies.family.env import FamilyDraws, FamilyVecEnv
    from uav_twin.policies.family.features import conditioned_act_fn
    from uav_twin.policies.family.train import _actor_visits, _teacher_centres, clone_greedy
    from uav_twin.policies.p3.env import P3Batch

    fam = load_family(_write(tmp_path, TINY))
    mapping = synthetic_mapping(4, PROFILE)
    cfg = DDPGConfig(net_arch=(32, 32), batch_size=64, n_envs=4, order="battery", repair="floor")
    env = FamilyVecEnv(fam, mapping, 4, repair="floor", order="battery", seed=1)
    model = ClippedDDPG.from_config(env, cfg, seed=1)
    warm = clone_greedy(model, env, episodes=8, steps=50, critic_steps=10, seed=1, dagger_rounds=2)
    assert len(warm["dagger"]) == 2 and warm["states"] == warm["demo_states"] + 2 * 8 * 24
    # the visited states are the actor's own day; each label is greedy's repaired step from there
    mu = model.actor.mu
    draws = FamilyDraws(fam, mapping, 77, feasible_only=True)
    X, Y = _actor_visits(mu, env, 1, draws)
    p = FamilyDraws(fam, mapping, 77, feasible_only=True).problem()
    act = lambda o: mu(th.as_tensor(o)).detach().numpy()  # noqa: E731
    day = rollout(p, conditioned_act_fn(act, fam, p), repair="floor", order="battery")
    b = P3Batch(p, 1, repair="floor", order="battery")
    for t in range(p.n_hours):
        assert np.array_equal(Y[t : t + 1], _teacher_centres(p, b, "floor", fam.n_max)), t
        b.step_levels(day[t][None])
    assert X.shape == (24, obs_dim(fam.n_max))


def test_dagger_rounds_refine_the_greedy_warm_start_of_a_family(tmp_path, capsys):
    fam = _write(tmp_path, TINY)
    for argv, words in (
        (["--family", str(fam)], "add --warm-start greedy"),
        (["--warm-start", "greedy"], "train --family FAMILY.toml"),
    ):
        out = tmp_path / "m"
        assert main(["train", *argv, "--dagger-rounds", "2", "--episodes", "1", "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert words in err and len(err.splitlines()) == 1 and not out.exists()


def test_teacher_labels_of_interchangeable_uavs_are_sorted_and_fly_the_same_hour():
    from uav_twin.policies.family.train import _canonical_centres
    from uav_twin.policies.greedy import greedy_levels
    from uav_twin.policies.p3.env import P3Batch, action_to_levels, apply_repair, level_to_action

    e = np.array([[400.0, 400.0, 400.0, 400.0, 250.0, 250.0]])
    prev = np.array([[2, 2, 2, 2, 1, 1]])
    perm = np.arange(6)[None]
    y = _canonical_centres(e, prev, perm, np.array([[2, 1, 0, 1, 2, 1]]), 8)
    assert np.array_equal(action_to_levels(y[0, :6]), [1, 1, 2, 0, 1, 2]) and not y[0, 6:].any()
    y = _canonical_centres(e, np.array([[2, 1, 2, 1, 0, 1]]), perm, np.array([[2, 1, 0, 1, 2, 1]]), 6)
    assert np.array_equal(action_to_levels(y[0]), [2, 1, 0, 1, 2, 1])  # no two alike: unchanged
    # on a fleet that starts alike, greedy through the promote-rollout repair picks among alike
    # UAVs in hour 12; the sorted labels fly the same hour as the teacher's own
    mp = synthetic_mapping(12, PROFILE)
    p = make_problem(Scenario().override(**{"fleet.n_uavs": 12, "service.p_min": 0.9}), mp)
    b = P3Batch(p, 1, repair="promote-rollout", order="battery")
    for t in range(12):
        b.step_levels(greedy_levels(p, t, b.prev, b.e))
    lv = apply_repair(p, "promote-rollout", 12, b.prev, b.e, greedy_levels(p, 12, b.prev, b.e))
    perm = b.slots()
    slot_lv = np.take_along_axis(lv, perm, axis=1)
    canon = action_to_levels(_canonical_centres(b.e, b.prev, perm, slot_lv, 12))
    assert not np.array_equal(canon, slot_lv)  # the teacher's levels were not in the sorted order
    flown = []
    for agent in (slot_lv, canon):
        c = P3Batch(p, 1, repair="none", order="battery")
        c.t, c.e, c.prev = b.t, b.e.copy(), b.prev.copy()
        _, _, _, comps = c.step(level_to_action(agent))
        flown.append((float(comps["objective"][0]), sorted(zip(np.round(c.e[0], 6), c.prev[0], strict=True))))
    assert flown[0][0] == pytest.approx(flown[1][0], rel=1e-12) and flown[0][1] == flown[1][1]


def test_a_generalist_trained_on_another_observation_length_is_one_line(tmp_path, capsys):
    import shutil

    import torch as th

    from uav_twin.policies.actor.model import build_actor, load_meta
    from uav_twin.policies.planners import DEFAULT_MAPPING, FAMILY_DDPG_MODEL

    if not (FAMILY_DDPG_MODEL / "actor.pt").is_file() or not DEFAULT_MAPPING.is_file():
        pytest.skip("no shipped generalist / mapping")
    meta = load_meta(FAMILY_DDPG_MODEL)
    old = tmp_path / "old"
    old.mkdir()
    shutil.copyfile(FAMILY_DDPG_MODEL / "meta.json", old / "meta.json")
    short = meta.obs_dim - 2 * meta.n_uavs  # the observation without the per-slot floor and safety parts
    th.save(build_actor(short, meta.n_uavs, meta.config.net_arch).state_dict(), old / "actor.pt")
    member = _member_file(tmp_path, "in.toml", **{"fleet.n_uavs": 20})
    out = tmp_path / "plan.json"
    rc = main(["plan", "--policy", "ddpg", "--model", str(old), "--scenario", str(member), "--out", str(out)])
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and sum("error:" in line for line in lines) == 1 and not out.exists()
    assert f"reads {short} observation values" in lines[-1] and str(meta.obs_dim) in lines[-1]
    assert "uav-twin train" in lines[-1]


def test_the_generalist_plans_its_raw_day_where_only_the_repair_breaks_it(tmp_path):
    from uav_twin.policies.actor.plan import ddpg_schedule
    from uav_twin.policies.planners import DEFAULT_MAPPING, FAMILY_DDPG_MODEL, default_mapping

    if not (FAMILY_DDPG_MODEL / "actor.pt").is_file() or not DEFAULT_MAPPING.is_file():
        pytest.skip("no shipped generalist / mapping")
    p = make_problem(Scenario(), default_mapping(24)[0])  # the paper's scenario, inside the family
    repaired = ddpg_schedule(p, FAMILY_DDPG_MODEL, repair="promote-rollout")[0]
    raw = ddpg_schedule(p, FAMILY_DDPG_MODEL, repair="none")[0]
    sched, info = ddpg_schedule(p, FAMILY_DDPG_MODEL)
    if not p.evaluate(repaired).feasible and p.evaluate(raw).feasible:
        assert np.array_equal(sched, raw) and info["repair"] == "none" and info["repaired_infeasible"]
    else:
        assert np.array_equal(sched, repaired) and "repaired_infeasible" not in info
    out = tmp_path / "plan.json"
    assert main(["plan", "--policy", "ddpg", "--model", "family", "--out", str(out)]) == 0
    plan = load_plan(out)
    assert plan.evaluate().feasible and plan.generator["repair"] == info["repair"]
