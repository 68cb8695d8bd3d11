"""Benchmark: real ArduCopter SITL vehicles behind ``uav-twin netem``, flown by ``uav-twin run --connect``.

The 3 UAVs of the bundled day that move most in hours 9-11 become a small plan (as in
``bench_sitl.py``); ``uav-twin sitl`` starts one ArduCopter per UAV, one ``uav-twin netem`` proxy sits
in front of each (``--loss P`` both ways, seeded per vehicle), and ``uav-twin run --connect ... --hours
9-11`` flies the window through them.  Per loss: items reached of those due, missions lost, vehicles
left on the ground, protocol retries and whole restarts, the links' measured step loss and round trip,
the exit status and wall time.  Usage::

    .venv/bin/python bench/bench_netem_sitl.py [--loss 0 0.2] [--hours 9-11] [--uavs 3] [--bringup-wall 60]

Needs the ArduCopter SITL build (``UAV_TWIN_SITL_DIR``, else the workspace's ``shared/sitl``).  Wall
times depend on the machine and on what else runs on it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent / "tests")]

from bench_sitl import busy_plan  # noqa: E402

from support import BENCH_PORTS, free_base_port, uav_twin_argv  # noqa: E402
from uav_twin.commands.run import default_plan_path  # noqa: E402
from uav_twin.missions.plan import load_plan  # noqa: E402


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in reversed(procs):
        p.terminate()
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()


def fly(tmp: Path, plan: Path, hours: str, n: int, loss: float, bringup_wall_s: float) -> dict:
    procs: list[subprocess.Popen] = []
    try:
        base = free_base_port(n, ports=BENCH_PORTS)
        argv = uav_twin_argv("sitl", "--autopilot", "ardupilot", "--plan", str(plan), "--hours", hours)
        argv += ["--bringup-wall", f"{bringup_wall_s:g}"]
        sitl = subprocess.Popen([*argv, "--base-port", str(base)], stdout=subprocess.PIPE, text=True)
        procs.append(sitl)
        line = ""
        while not line.startswith("uav-twin run --connect"):
            line = sitl.stdout.readline()  # type: ignore[union-attr]
            if not line:
                raise SystemExit("uav-twin sitl ended before printing its --connect line")
        ports = [int(u.rsplit(":", 1)[1]) for u in line.split()[3:] if u.startswith("udpin")]
        gs_base = free_base_port(n, ports=BENCH_PORTS)
        for k, p in enumerate(ports):
            nargv = uav_twin_argv("netem", "--listen", str(p), "--forward", f"127.0.0.1:{gs_base + k}")
            nargv += ["--loss", str(loss), "--seed", str(10 + 2 * k), "--quiet"]
            procs.append(subprocess.Popen(nargv))
        out = tmp / f"loss{loss:g}" / "day.mcap"
        out.parent.mkdir(parents=True)
        urls = [f"udpin://127.0.0.1:{gs_base + k}" for k in range(len(ports))]
        rargv = uav_twin_argv(
            "run", "--plan", str(plan), "--hours", hours, "--out", str(out), "--no-progress"
        )
        t0 = time.perf_counter()
        proc = subprocess.run([*rargv, "--connect", *urls], capture_output=True, text=True, timeout=1800)
        wall = time.perf_counter() - t0
        f = out.parent / "summary.json"
        return {
            "rc": proc.returncode,
            "wall": wall,
            "summary": json.loads(f.read_text()) if f.is_file() else None,
            "err": proc.stderr.strip().splitlines()[-3:],
        }
    finally:
        _stop(procs)


def report(loss: float, r: dict) -> None:
    s = r["summary"]
    if s is None:
        print(f"loss {loss:4.0%}: no summary, rc {r['rc']}: {r['err']}")
        return
    run, tot = s["run"], s["totals"]
    due = sum(u["items"] for u in s["uavs"])
    got = sum(u["items_reached"] for u in s["uavs"])
    links = run.get("links", [])
    step_loss = [lk["step_loss"] for lk in links if lk["step_loss"] is not None]
    rtt = [lk["rtt_ms"] for lk in links if lk["rtt_ms"] is not None]
    print(
        f"loss {loss:4.0%}: rc {r['rc']}, items reached {got} / {due} (missed {tot['items_missed']}), "
        f"missions lost {run['missions_lost']}, left on the ground {len(run.get('vehicle_failures', []))}, "
        f"retries {run['retries']['total']}, restarts {run.get('restarts', {}).get('total', 0)}, "
        f"step loss {max(step_loss, default=0):.3f} max, rtt {max(rtt, default=0):.1f} ms max, "
        f"wall {r['wall']:.0f} s"
    )
    if r["rc"] not in (0, 1):
        print(f"    {r['err']}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loss", type=float, nargs="+", default=[0.0, 0.2])
    ap.add_argument("--hours", default="9-11")
    ap.add_argument("--uavs", type=int, default=3)
    ap.add_argument(
        "--bringup-wall", type=float, default=60.0, help="wall s the window allows the bring-up (60)"
    )
    args = ap.parse_args()
    a, _, b = args.hours.partition("-")
    tmp = Path(tempfile.mkdtemp(prefix="bench_netem_sitl_"))
    sub, cols = busy_plan(load_plan(default_plan_path()), int(a), int(b), args.uavs)
    plan = tmp / "plan.json"
    sub.save(plan)
    print(
        f"ArduCopter x {args.uavs} behind uav-twin netem, hours {args.hours}, the default plan's UAVs {cols}"
    )
    for loss in args.loss:
        report(loss, fly(tmp, plan, args.hours, args.uavs, loss, args.bringup_wall))
        sys.stdout.flush()
    print(f"logs in {tmp}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
