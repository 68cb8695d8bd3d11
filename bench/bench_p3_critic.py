"""Can the Table II critic resolve the decision that beats greedy, given exact targets?

    .venv/bin/python bench/bench_p3_critic.py [--uavs 17] [--c 0.1] [--updates 20000] [--days 16]

Policy evaluation only, no actor: the policy is fixed to greedy (policies.greedy, acting by
battery rank), the data are 16 x 256 greedy days with Table II's exploration noise (variance
0.2 in relaxed units; ``--noise-var``) through the floor repair, storing the applied action.
Every target is exact, run out on the known hourly model (policies.p3.day.policy_returns):

  Q   the critic learns Q(s, a) = r + gamma V(s')                (the quantity DDPG's critic learns)
  A   the critic learns A(s, a) = r + gamma V(s') - V(s)         (critic_target="rollout-adv")

A 2 x 400 ReLU critic (Adam, lr 1e-4, L2 1e-4, clip 1, batch 512, as Table II) is fitted to each,
and along the greedy day (policies.actor.diagnose.extra_server_points) we print, at several update
counts: the share of hours where the critic's advantage of one extra server has the true sign,
and its mean absolute error against the mean true advantage.  This separates "the critic cannot
represent or fit the signal" from "the bootstrap / moving policy spoils it".
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from uav_twin.policies.actor.diagnose import extra_server_points
from uav_twin.policies.common.problem import make_problem
from uav_twin.policies.greedy import greedy_levels
from uav_twin.policies.p3 import P3Batch
from uav_twin.policies.p3.day import policy_returns
from uav_twin.policies.p3.env import level_to_action, state_from_obs
from uav_twin.policies.planners import default_mapping
from uav_twin.twin.model.scenario import Scenario

GAMMA, SCALE = 0.99, 0.01


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--uavs", type=int, default=17)
    ap.add_argument("--c", type=float, default=0.1, help="C, the energy weight of the objective")
    ap.add_argument("--updates", type=int, default=20000)
    ap.add_argument("--days", type=int, default=16, help="batches of 256 noisy greedy days")
    ap.add_argument("--noise-var", type=float, default=0.2, help="exploration variance (relaxed units)")
    ap.add_argument("--targets", default="Q,A", help="which critics to fit: Q, A or both")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    import torch as th

    th.set_num_threads(1)
    th.manual_seed(args.seed)
    mapping, source = default_mapping(17)
    s = Scenario().override(
        **{"fleet.n_uavs": args.uavs, "service.c_energy": args.c, "reward.energy_weight": 1.0}
    )
    p = make_problem(s, mapping)
    N, T = p.n_uavs, p.n_hours
    kw = {"gamma": GAMMA, "reward_scale": SCALE, "repair": "floor", "order": "battery"}

    def greedy_act(o: np.ndarray) -> np.ndarray:
        e, lv, t = state_from_obs(p, o)
        out = np.zeros(e.shape)
        for h in np.unique(t[t < T]):
            rows = np.flatnonzero(t == h)
            out[rows] = level_to_action(greedy_levels(p, int(h), lv[rows], e[rows]))
        return out

    rng = np.random.default_rng(args.seed)
    std = np.sqrt(args.noise_var) / 1.5  # Table II's floor is 0.2 (relaxed units); agent's units
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("o", "a", "r", "o2", "d")}
    t0 = time.perf_counter()
    for _ in range(args.days):
        b = P3Batch(p, 256, repair="floor", order="battery")
        o = b.reset()
        for _t in range(T):
            x = np.clip(greedy_act(o) + std * rng.standard_normal((256, N)), -1, 1)
            o2, r, d, comps = b.step(x)
            for k, v in zip(
                cols,
                (o, level_to_action(comps["agent_levels"]), r * SCALE, o2, np.full(256, float(d))),
                strict=True,
            ):
                cols[k].append(v)
            o = o2
    O, A, R, O2, D = (np.concatenate(cols[k]) for k in cols)
    v_next = policy_returns(p, O2, greedy_act, **kw)
    v_here = policy_returns(p, O, greedy_act, **kw)
    print(
        f"N = {N}, C = {args.c}, mapping {source}: {len(O):,} noisy greedy transitions, exact targets in "
        f"{time.perf_counter() - t0:.1f} s"
    )
    pts = extra_server_points(p, repair="floor", order="battery", gamma=GAMMA, reward_scale=SCALE)
    true_adv = np.array([pt.v_extra - pt.v_greedy for pt in pts])
    print(f"true extra-server advantage along the greedy day: mean |A| {np.mean(np.abs(true_adv)):.3f}")
    print(" ", " ".join(f"h{pt.hour}:{a:+.2f}" for pt, a in zip(pts, true_adv, strict=True)))
    co = th.as_tensor(np.stack([pt.obs for pt in pts]))
    cg = th.as_tensor(level_to_action(np.stack([pt.greedy for pt in pts])))
    ca = th.as_tensor(level_to_action(np.stack([pt.extra for pt in pts])))
    checks = sorted({c for c in (1000, 2500, 5000, 10000, 20000, 40000) if c < args.updates} | {args.updates})
    print(
        f"{'target':6} {'updates':>8} {'s':>6} {'sign right':>10} {'|adv err|':>9}"
        f"  (signal {np.mean(np.abs(true_adv)):.3f})"
    )
    for name in args.targets.split(","):
        y = R + GAMMA * (1 - D) * v_next - (v_here if name == "A" else 0.0)
        net = th.nn.Sequential(
            th.nn.Linear(3 * N + 1, 400),
            th.nn.ReLU(),
            th.nn.Linear(400, 400),
            th.nn.ReLU(),
            th.nn.Linear(400, 1),
        )
        opt = th.optim.Adam(net.parameters(), lr=1e-4, weight_decay=1e-4)
        Ot, At = th.as_tensor(O), th.as_tensor(A)
        Yt = th.as_tensor(y.astype(np.float32))[:, None]
        t1 = time.perf_counter()
        for k in range(1, args.updates + 1):
            i = th.as_tensor(rng.integers(0, len(O), 512))
            loss = ((net(th.cat([Ot[i], At[i]], 1)) - Yt[i]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            if k in checks:
                with th.no_grad():
                    adv = (net(th.cat([co, ca], 1)) - net(th.cat([co, cg], 1))).numpy()[:, 0]
                sign = np.mean(np.sign(adv) == np.sign(true_adv))
                err = np.mean(np.abs(adv - true_adv))
                print(f"{name:6} {k:8d} {time.perf_counter() - t1:6.0f} {sign:10.0%} {err:9.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
