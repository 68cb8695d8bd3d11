"""Benchmark: one 24-cell plan sweep (fleet sizes 17-24 x greedy, rollout, exact on the paper's day)
on embedded Ray with 1 worker and with 2 (wall time, speed-up), then on a two-node Ray cluster
started here as separate processes (``ray start --head``, then ``ray start --address ...`` with its own
resources), joined with ``--address``: it completes, and the table's ``node`` column shows which node
ran each cell.  Run as a script::

    .venv/bin/python bench/bench_sweep.py [--skip-cluster] [--sizes 17-24]

Wall times depend on the machine and on what else runs on it.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
RAY = str(Path(sys.executable).with_name("ray"))


def sweep_file(d: Path, sizes: list[int]) -> Path:
    f = d / "bench.toml"
    f.write_text(
        '[sweep]\nrun = "plan"\n[grid]\n'
        f'"fleet.n_uavs" = {sizes}\nplanner = ["greedy", "rollout", "exact"]\n'
        "[options]\ntime_limit = 60\n"
    )
    return f


def sweep(f: Path, out: Path, *flags: str) -> float:
    t0 = time.perf_counter()
    argv = [sys.executable, "-m", "uav_twin", "sweep", str(f), "--out", str(out), "--quiet", *flags]
    proc = subprocess.run(argv, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"sweep {flags} failed ({proc.returncode}): {proc.stdout}{proc.stderr}")
    return wall


def cluster(port: int) -> list[list[str]]:
    """Start a head with 1 CPU and a second node with 1 CPU on this machine; the stop command."""
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    head = [RAY, "start", "--head", f"--port={port}", "--num-cpus=1", "--include-dashboard=false"]
    subprocess.run([*head, '--resources={"head": 1}'], check=True, capture_output=True, env=env)
    worker = [RAY, "start", f"--address=127.0.0.1:{port}", "--num-cpus=1", '--resources={"second": 1}']
    subprocess.run(worker, check=True, capture_output=True, env=env)
    return [[RAY, "stop", "--force"]]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="17-24", help="fleet sizes A-B (8 sizes x 3 planners = 24 cells)")
    ap.add_argument("--skip-cluster", action="store_true")
    args = ap.parse_args()
    a, _, b = args.sizes.partition("-")
    sizes = list(range(int(a), int(b) + 1))
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    try:
        f = sweep_file(tmp, sizes)
        print(f"== {len(sizes) * 3} cells: fleet sizes {sizes[0]}-{sizes[-1]} x greedy, rollout, exact")
        walls = {k: sweep(f, tmp / f"w{k}", "--workers", str(k)) for k in (1, 2)}
        t1 = pd.read_csv(tmp / "w1" / "results.csv")
        print(f"embedded, 1 worker : {walls[1]:7.1f} s (cells' own time {t1['wall_s'].sum():.1f} s)")
        print(f"embedded, 2 workers: {walls[2]:7.1f} s  speed-up {walls[1] / walls[2]:.2f}x")
        for planner, g in t1.groupby("planner"):
            print(
                f"  {planner:<8} mean cell {g['wall_s'].mean():6.2f} s, "
                f"objective {g['objective'].min():.1f}-{g['objective'].max():.1f}"
            )
        if not args.skip_cluster:
            stop = cluster(6391)
            try:
                wall = sweep(f, tmp / "cluster", "--address", "127.0.0.1:6391")
            finally:
                for cmd in stop:
                    subprocess.run(cmd, capture_output=True)
            t = pd.read_csv(tmp / "cluster" / "results.csv")
            nodes = Counter(t["node"])
            print(f"two-node cluster   : {wall:7.1f} s, {int((t['status'] == 'ok').sum())}/{len(t)} cells ok")
            for node, n in nodes.most_common():
                print(f"  node {node}: {n} cells")
            same = (t.set_index("cell")["objective"] - t1.set_index("cell")["objective"]).abs().max()
            print(f"  objectives equal to the embedded run's within {same:.2e}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
