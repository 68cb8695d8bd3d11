"""P2 benchmark: mapping time, placement quality side by side, association throughput.

    .venv/bin/python bench/bench_p2.py [--ddpg-steps 3000] [--quick]

Prints (1) the time to compute the default mapping, 24 hours x m = 0..15, with the default
optimiser (target < 60 s on the 2-core machine); (2) on the same users, served users of DDPG,
the default optimiser, a random placement (mean and best of 50), a slow multi-start reference,
and the upper bound (users inside any possible coverage, capped by m x RB capacity), with the
default's gap to the best placement any method found; (3) placements evaluated per second at
700 users and 6 UAVs.  Timings on a shared machine are noisy: compare within one run.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch

from uav_twin.policies.p2.ddpg import ddpg_place
from uav_twin.policies.p2.mapping import compute_mapping
from uav_twin.policies.p2.placement import greedy_curve, multistart, random_placement, upper_bound
from uav_twin.policies.p2.users import hour_users
from uav_twin.twin.model.evaluate import min_serving
from uav_twin.twin.model.radio import RadioModel, associate
from uav_twin.twin.model.scenario import Scenario

CASES = [(5, 1), (6, 2), (7, 4), (11, 5), (9, 6), (13, 6), (16, 8)]


def bench_mapping(s: Scenario) -> float:
    t0 = time.perf_counter()
    mp = compute_mapping(s, n_uavs=15)
    dt = time.perf_counter() - t0
    mins = min_serving(mp.served_array(), mp.total_users, s.service.p_min)
    print(f"mapping: 24 h x m = 0..15, default optimiser: {dt:.1f} s (target < 60 s)")
    print(f"  min serving per hour: {mins.tolist()}")
    return dt


def bench_quality(s: Scenario, ddpg_steps: int, cases: list[tuple[int, int]]) -> None:
    model = RadioModel.from_scenario(s)
    print(f"\nquality (served users; DDPG {ddpg_steps} steps per case, best state visited):")
    hdr = f"{'hour':>4} {'m':>2} {'users':>5} | {'DDPG':>5} {'default':>7} {'random':>6} {'rnd-best':>8} "
    hdr += f"{'multi':>5} {'UB':>5} | {'gap%':>5} {'t_def':>6} {'t_ddpg':>6}"
    print(hdr)
    gaps, never_below = [], True
    for t, m in cases:
        users = hour_users(s, t)
        t0 = time.perf_counter()
        g = greedy_curve(users, m, model, seed=int(s.users.seed) * 100 + t)
        t_def = time.perf_counter() - t0
        n_def = g.served[m]
        rng = np.random.default_rng(t)
        rnd = [random_placement(users, m, model, rng)[1] for _ in range(50)]
        t0 = time.perf_counter()
        _, n_ddpg, _ = ddpg_place(users, m, model, steps=ddpg_steps, seed=t * 10 + m)
        t_ddpg = time.perf_counter() - t0
        _, n_multi = multistart(users, m, model, seed=t, init=g.positions[m])
        ub = upper_bound(users, m, model)
        best = max(n_def, n_ddpg, max(rnd), n_multi)
        gap = 100.0 * (best - n_def) / max(1, best)
        gaps.append(gap)
        never_below &= n_def >= n_ddpg
        print(
            f"{t:>4} {m:>2} {len(users):>5} | {n_ddpg:>5} {n_def:>7} {np.mean(rnd):>6.1f} {max(rnd):>8} "
            f"{n_multi:>5} {ub:>5} | {gap:>5.2f} {t_def:>6.2f} {t_ddpg:>6.1f}"
        )
    print(
        f"  default within 2 % of the best any method found: {max(gaps) <= 2.0} (worst gap {max(gaps):.2f} %)"
    )
    print(f"  default never below DDPG: {never_below}")


def bench_throughput(s: Scenario) -> None:
    model = RadioModel.from_scenario(s)
    rng = np.random.default_rng(0)
    users = rng.uniform(-1000, 1000, size=(700, 2))
    P = rng.uniform(-1000, 1000, size=(6, 2))
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 2.0:
        associate(users, P, model)
        n += 1
    single = n / (time.perf_counter() - t0)
    PB = rng.uniform(-1000, 1000, size=(64, 6, 2))
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 2.0:
        associate(users, PB, model)
        n += 64
    batched = n / (time.perf_counter() - t0)
    print("\nassociation throughput, 700 users x 6 UAVs (uniform):")
    print(f"  one placement per call: {single:,.0f} placements/s")
    print(f"  batches of 64:          {batched:,.0f} placements/s")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ddpg-steps", type=int, default=3000)
    ap.add_argument("--quick", action="store_true", help="three quality cases, 1000 DDPG steps")
    args = ap.parse_args()
    torch.set_num_threads(1)
    s = Scenario()
    print(f"machine: {os.cpu_count()} CPUs (shared; timings are noisy)")
    bench_throughput(s)
    bench_mapping(s)
    cases = CASES[:3] if args.quick else CASES
    bench_quality(s, 1000 if args.quick else args.ddpg_steps, cases)
    return 0


if __name__ == "__main__":
    sys.exit(main())
