"""City-scale benchmark: the shipped ``city`` scenario (150 UAVs, 10 km x 10 km, 10x the paper's users).

    .venv/bin/python bench/bench_city.py [--mapping FILE] [--shards 1,2] [--skip-run] [--json FILE]

(1) ``uav-twin p2 --scenario city``: the mapping for every hour and m = 0..150, the hours on every
    core (target: under 10 minutes);
(2) ``uav-twin plan --scenario city --policy exact``: time, status and proven gap (target: under
    30 s), and the flow's size for 17 and for 150 UAVs (the graph does not grow with N);
(3) ``uav-twin run --plan ... --speed max --twin-shards K`` for each K of ``--shards`` (default 1):
    all 150 vehicles in the twin (in K processes), the executor holding their 150 links, the day's
    MCAP (target: under 5 minutes): wall time, exit status, items missed, violations, the log's size.
Peak memory is each command's largest process (``wait4``'s max RSS).  Timings on the shared 2-core
machine are noisy: compare within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from uav_twin.policies.common.problem import make_problem
from uav_twin.policies.exact.flow import build_flow
from uav_twin.twin.model.mapping import load_mapping
from uav_twin.twin.model.scenario import load_scenario


def _cli(*args: str) -> dict:
    """Run ``uav-twin ARGS``: wall s, exit status, peak RSS MB (largest process), its stdout."""
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "uav_twin", *args], stdout=subprocess.PIPE, text=True)
    out = p.stdout.read()
    _, status, ru = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    wall = round(time.perf_counter() - t0, 1)
    row = {"wall_s": wall, "exit": p.returncode, "peak_mb": ru.ru_maxrss // 1024}
    if p.returncode not in (0, 1):
        raise SystemExit(f"uav-twin {args[0]} failed (exit {p.returncode})")
    row["stdout"] = out
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mapping", help="an existing city mapping (skips step 1)")
    ap.add_argument("--shards", default="1", help="twin processes to try in step 3, e.g. 1,2 (default 1)")
    ap.add_argument("--skip-run", action="store_true", help="skip step 3")
    ap.add_argument("--json")
    a = ap.parse_args()
    s = load_scenario("city")
    out: dict = {"n_uavs": s.fleet.n_uavs, "users_peak": max(s.users.per_hour)}
    with tempfile.TemporaryDirectory() as tmp:
        mapping = Path(a.mapping or Path(tmp) / "city-map.json")
        if not a.mapping:
            r = _cli("p2", "--scenario", "city", "--out", str(mapping), "--quiet")
            out["p2"] = {k: r[k] for k in ("wall_s", "peak_mb")}
            print(f"p2: {r['wall_s']} s wall, peak {r['peak_mb']} MB", flush=True)
        m = load_mapping(mapping)
        plan = Path(tmp) / "city-plan.json"
        flags = ("--scenario", "city", "--mapping", str(mapping), "--policy", "exact")
        r = _cli("plan", *flags, "--out", str(plan))
        gen = json.loads(plan.read_text())["generator"]
        arcs = {
            n: build_flow(make_problem(s.override(**{"fleet.n_uavs": n}), m), bin_wh=2.0).n_arcs
            for n in (17, 150)
        }
        out["p3"] = {
            "wall_s": r["wall_s"],
            "plan_time_s": round(gen["plan_time_s"], 1),
            "status": gen["status"],
            "gap": gen["gap"],
            "objective": round(gen["objective"], 1),
            "arcs_n17": arcs[17],
            "arcs_n150": arcs[150],
            "peak_mb": r["peak_mb"],
        }
        print(
            f"plan exact: {gen['plan_time_s']:.1f} s in the solver ({r['wall_s']} s wall), {gen['status']}, "
            f"gap {gen['gap']:.2%}, objective {gen['objective']:.1f}; arcs {arcs[17]} (N = 17) vs "
            f"{arcs[150]} (N = 150)",
            flush=True,
        )
        for k in [] if a.skip_run else [int(x) for x in a.shards.split(",")]:
            log = Path(tmp) / f"run{k}" / "city.mcap"
            flags = ("--speed", "max", "--twin-shards", str(k), "--no-progress")
            r = _cli("run", "--plan", str(plan), *flags, "--out", str(log))
            tot = json.loads((log.parent / "summary.json").read_text())["totals"]
            run = {
                "twin_shards": k,
                "wall_s": r["wall_s"],
                "exit": r["exit"],
                "peak_mb": r["peak_mb"],
                "log_mb": round(log.stat().st_size / 1e6, 1),
                "items_missed": tot["items_missed"],
                "violations": 2 * tot["hours"] - tot["service_ok_hours"] - tot["sustainable_hours"],
                "objective": tot.get("objective"),
            }
            out.setdefault("runs", []).append(run)
            log.unlink()
            print(
                f"run --speed max --twin-shards {k}: {run['wall_s']} s wall, exit {run['exit']}, "
                f"{run['items_missed']} items missed, {run['violations']} violations, "
                f"log {run['log_mb']} MB, peak {run['peak_mb']} MB",
                flush=True,
            )
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
