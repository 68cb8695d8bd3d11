"""Benchmark: the bundled 17-UAV day through a bad link, at full scale.

``uav-twin run --speed max`` on the bundled plan with the default protocol timeouts, every link
impaired both ways: loss 10 / 20 / 30 / 40 %, and 30 % with 5 % duplication, 5 % reordering and
20 +- 10 ms delay, each with 3 fault seeds, beside the fault-free day.  Per row: days completed (exit 0
or 1 with every hour observed), missions lost and vehicles left on the ground (target 0 in every row),
protocol retries and whole restarts, the links' measured step and frame loss and round trip, served users and
wall time against the fault-free day.  Usage::

    .venv/bin/python bench/bench_faults_fleet.py [--seeds 3] [--only "loss 30 %" ...]

Ports 40000+ (benches), probed free.  The machine is shared: wall times are noisy.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' support module

from support import BENCH_PORTS, free_base_port, uav_twin_argv

ROWS = [
    ("none", ()),
    ("loss 10 %", ("--loss", "0.1")),
    ("loss 20 %", ("--loss", "0.2")),
    ("loss 30 %", ("--loss", "0.3")),
    ("loss 40 %", ("--loss", "0.4")),
    (
        "30 % + dup/reorder/delay",
        ("--loss", "0.3", "--duplicate", "0.05", "--reorder", "0.05", "--delay", "0.02", "--jitter", "0.01"),
    ),
]


def fly(tmp: Path, flags: tuple[str, ...], seed: int) -> dict:
    out = tmp / f"s{seed}_{abs(hash(flags))}" / "day.mcap"
    out.parent.mkdir(parents=True)
    base = free_base_port(17, ports=BENCH_PORTS)
    argv = uav_twin_argv(
        "run", "--speed", "max", "--out", str(out), "--no-progress", "--base-port", str(base)
    )
    argv += [*flags, "--fault-seed", str(seed)] if flags else []
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t0
    f = out.parent / "summary.json"
    s = json.loads(f.read_text()) if f.is_file() else None
    row = {"rc": proc.returncode, "wall": wall, "summary": s, "err": proc.stderr.strip().splitlines()[-1:]}
    return row


def report(name: str, runs: list[dict], ref: dict | None) -> None:
    done = lost = failed = 0
    retries, restarts, served, walls, loss, rtt, frames = [], [], [], [], [], [], []
    for r in runs:
        s = r["summary"]
        walls.append(r["wall"])
        if s is None:
            continue
        run, tot = s["run"], s["totals"]
        done += int(r["rc"] in (0, 1) and tot["hours_observed"] == tot["hours"])
        lost += run["missions_lost"]
        failed += len(run.get("vehicle_failures", []))
        retries.append(run["retries"]["total"])
        restarts.append(run.get("restarts", {}).get("total", 0))
        served.append(tot["served_users"])
        links = run.get("links", [])
        loss += [lk["step_loss"] for lk in links if lk["step_loss"] is not None]
        rtt += [lk["rtt_ms"] for lk in links if lk["rtt_ms"] is not None]
        frames += [lk["frame_loss"] for lk in links if lk.get("frames")]
    ref_served = ref["summary"]["totals"]["served_users"] if ref and ref["summary"] else None
    ref_wall = ref["wall"] if ref else None
    print(
        f"{name:<26} days {done}/{len(runs)}  missions lost {lost}  left on ground {failed}  "
        f"retries {_mean(retries):>7}  restarts {_mean(restarts):>5}  step loss {_mean(loss, '.3f'):>6}  "
        f"frame loss {_mean(frames, '.3f'):>6}  rtt {_mean(rtt, '.1f'):>6} ms  served {_mean(served, '.0f')}"
        + (f" ({statistics.mean(served) / ref_served:.3f} of fault-free)" if served and ref_served else "")
        + f"  wall {_mean(walls, '.1f')} s"
        + (f" ({statistics.mean(walls) / ref_wall:.2f}x)" if ref_wall else "")
    )
    for r in runs:
        if r["rc"] not in (0, 1):
            print(f"    rc {r['rc']}: {r['err']}")


def _mean(xs: list, fmt: str = ".0f") -> str:
    return format(statistics.mean(xs), fmt) if xs else "-"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--only", action="append", default=[])
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_faults_fleet_"))
    ref = None
    for name, flags in ROWS:
        if args.only and name not in args.only and name != "none":
            continue
        seeds = range(1) if not flags else range(1, args.seeds + 1)
        runs = [fly(tmp, flags, seed) for seed in seeds]
        if not flags:
            ref = runs[0]
        report(name, runs, ref)
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
