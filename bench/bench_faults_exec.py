"""Benchmark: the executor's fault matrix.

Every row flies the same short plan (3 UAVs, 4 h, ``ROWS`` below) through ``uav-twin run`` (the
front door; the embedded twin in its child process unless the row needs a twin of its own) and
prints, per fault: did the day complete, missions lost (target 0), MAVLink messages lost on the way
to the log (beyond what the faulty link itself dropped), served users vs the fault-free day, protocol
retries, and the wall time.  Rows:

* ``none``: the fault-free day (the reference for served users);
* ``loss 5/20/40 %``: ``--loss P`` both ways on every link (``--protocol-timeout 0.5``);
* ``delay 100 ms``: ``--delay 0.1`` both ways;
* ``kill + attach``: ``uav-twin twin`` runs the fleet, ``uav-twin run --connect`` is SIGKILLed mid-day,
  ``uav-twin run --connect --attach`` finishes it (served users: each hour from whichever log saw it);
* ``battery 50 %``: ``--fault uav=0,at=00:30,battery=0.5``, without and with ``--replan``;
* ``unplug 30 s``: ``--unplug 1@01:00=30`` at a speed where the day lasts longer than that;
* ``fuzz 30 s (signed)``: an in-process fleet (signing on, the executor signs) gets 30 s of hostile
  datagrams (``twin.testing.fuzz_fleet``) on every vehicle port while the executor flies the day.

Usage::

    .venv/bin/python bench/bench_faults_exec.py [--only NAME ...] [--fuzz-s 30] [--unplug-s 30]

Ports 40000+ (benches), probed free.  The machine is shared: wall times are noisy.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' support module

from support import port_free, run_argv, sigkill_when_grown, twin_argv, udpin_urls  # noqa: E402
from uav_twin.missions.config import HEADLESS, LinkConfig, RunConfig  # noqa: E402
from uav_twin.missions.demo import demo_plan  # noqa: E402
from uav_twin.missions.executor import run_plan  # noqa: E402
from uav_twin.tools.replay import replay_log  # noqa: E402
from uav_twin.twin.model.scenario import save_scenario  # noqa: E402

SCHED = [[1, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]  # 3 UAVs, 4 h; uav0 serves 2 h (a 50 % battery cannot)
P_MIN = 0.3
KEY = bytes(range(32))


_next_base = [41000]


def free_base(n: int = 3) -> int:
    b = _next_base[0]
    while b < 48000:
        if all(port_free(b + i) and port_free(b + 1000 + i) for i in range(n)):
            _next_base[0] = b + n + 7
            return b
        b += n + 7
    raise SystemExit("no free UDP ports in 41000-49000")


def served_by_hour(summary: dict) -> dict[int, float]:
    return {h["hour"]: h["served_users"] for h in summary["hours"] if h["observed"]}


def row_from_summary(name: str, rc: int, summary: dict | None, wall: float, extra: str = "") -> dict:
    if summary is None:
        return {"fault": name, "rc": rc, "completed": False, "wall_s": wall, "note": extra}
    run, tot = summary["run"], summary["totals"]
    return {
        "fault": name,
        "rc": rc,
        "completed": tot["hours_observed"] == len(SCHED) and "stopped" not in run,
        "followed": tot["schedule_followed"],
        "missions_lost": run.get("missions_lost", 0),
        "msgs_lost": run.get("mavlink_lost"),
        "link_dropped": sum((run.get("link_lost") or {}).values()) if run.get("link_lost") else 0,
        "served": tot["served_users"],
        "retries": run.get("retries", {}).get("total", 0),
        "wall_s": wall,
        "note": extra,
        "_summary": summary,
    }


def cli_run(tmp: Path, name: str, *flags: str, timeout: float = 300.0) -> dict:
    plan = tmp / "plan.json"
    out = tmp / f"{name.replace(' ', '_').replace('%', 'pct')}.mcap"
    spath = out.parent / "summary.json"
    spath.unlink(missing_ok=True)
    t0 = time.monotonic()
    cmd = run_argv(plan, out, "--quiet", "--base-port", str(free_base()), *flags)
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    wall = time.monotonic() - t0
    summary = json.loads(spath.read_text()) if spath.exists() else None
    note = ""
    if summary and summary.get("deviation"):
        fc = summary["deviation"]["forecasts"][0]
        note = (fc["breaks"] or "holds")[:60]
        if fc.get("replanned"):
            rp = summary["deviation"]["replans"][0]
            note = f"re-planned from h{rp['from_hour']}: {fc.get('replan_breaks') or 'holds'}"
    if summary and summary["run"].get("silences"):
        s = summary["run"]["silences"][0]
        note = (
            f"silent {s['silent_wall_s']:.1f} s, holds mission: {s.get('holds_mission')}; "
            f"{summary['totals'].get('uav_hours_unobserved', 0)} UAV-hour end(s) unobserved (served counts "
            "only what was seen)"
        )
    if r.returncode not in (0, 1):
        note = (r.stderr.strip().splitlines() or ["?"])[-1][:80]
    return row_from_summary(name, r.returncode, summary, wall, note)


def kill_attach(tmp: Path) -> dict:
    plan = tmp / "plan.json"
    scen = tmp / "scen.json"
    p = json.loads(plan.read_text())
    from uav_twin.missions.plan import load_plan

    save_scenario(load_plan(plan).scenario, scen)
    base = free_base()
    urls = udpin_urls(base, len(SCHED[0]))
    t0 = time.monotonic()
    twin = subprocess.Popen(
        twin_argv(len(SCHED[0]), base, scen, "--speed", "900", "--start-paused"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    del p
    try:
        first = tmp / "killed.mcap"
        run1_argv = run_argv(plan, first, "--connect", *urls, "--quiet")
        sigkill_when_grown(
            run1_argv, first, 1_000_000, 60, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        killed = replay_log(first)
        second = tmp / "attached.mcap"
        (tmp / "summary.json").unlink(missing_ok=True)
        r = subprocess.run(
            run_argv(plan, second, "--connect", *urls, "--attach", "--quiet"),
            capture_output=True,
            text=True,
            timeout=300,
        )
        wall = time.monotonic() - t0
        spath = tmp / "summary.json"
        summary = json.loads(spath.read_text()) if spath.exists() else None
        if summary is None:
            return row_from_summary("kill + attach", r.returncode, None, wall, r.stderr[-80:])
        hours = served_by_hour(killed.summary)
        hours.update(served_by_hour(summary))
        row = row_from_summary("kill + attach", r.returncode, summary, wall)
        row["completed"] = len(hours) == len(SCHED) and r.returncode in (0, 1)
        row["served"] = round(sum(hours.values()), 4)
        row["msgs_lost"] = None  # two clients, an external twin: not counted
        held = [e[2] for e in replay_log(second).events if "attached:" in e[2]]
        seen = sorted(served_by_hour(killed.summary))
        row["note"] = f"killed run saw hours {seen}; " + (held[0][len("attached: ") :] if held else "")
        row["missions_lost"] = summary["run"].get("missions_lost", 0)
        return row
    finally:
        twin.terminate()
        twin.wait(10)


def fuzz_signed(tmp: Path, seconds: float) -> dict:
    from support import Gcs, fuzz_fleet
    from uav_twin.twin.emulator.fleet import FleetEmulator

    plan = demo_plan(SCHED, spread_m=40.0, **{"service.p_min": P_MIN})
    n = plan.n_uavs
    base = free_base(n)
    speed = 4 * 3600 / (seconds + 6.0)  # the day lasts a little longer than the fuzzing
    stats: dict = {}
    with FleetEmulator(
        plan.scenario, n_uavs=n, base_port=base, speed=speed, start_paused=True, signing_key=KEY
    ) as fleet:

        def fuzz() -> None:
            fleet.wait_until(60.0, timeout_s=60)
            gcss = [Gcs(0) for _ in range(n)]
            try:
                stats.update(fuzz_fleet(fleet, gcss, seconds, seed=1, per_vehicle_hz=500.0))
            finally:
                for g in gcss:
                    g.close()

        th = threading.Thread(target=fuzz, daemon=True)
        th.start()
        t0 = time.monotonic()
        try:
            res = run_plan(
                plan,
                tmp / "fuzz.mcap",
                RunConfig(
                    connect=tuple(udpin_urls(base, n)),
                    link=LinkConfig(signing_key=KEY),
                    output=HEADLESS,
                ),
            )
            rc, summary = 0, res.summary
        except Exception as err:  # the row reports it
            rc, summary = 2, None
            stats["error"] = str(err)
        wall = time.monotonic() - t0
        th.join(seconds + 30)
        fs = fleet.stats()
    row = row_from_summary(f"fuzz {seconds:g} s (signed)", rc, summary, wall)
    row["msgs_lost"] = None
    row["note"] = (
        f"{stats.get('sent', 0)} hostile datagrams, twin dropped {int(fs['rx_dropped'])} "
        f"(rejected {int(fs['rx_rejected'])}), "
        f"fuzzer-side hb gap {stats.get('hb_max_gap_s', float('nan')):.2f} s"
        + (f"; {stats['error']}" if "error" in stats else "")
    )
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="+", help="rows whose name contains one of these words")
    ap.add_argument("--fuzz-s", type=float, default=30.0)
    ap.add_argument("--unplug-s", type=float, default=30.0)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_faults_exec_"))
    demo_plan(SCHED, spread_m=40.0, **{"service.p_min": P_MIN}).save(tmp / "plan.json")
    pt = ["--protocol-timeout", "0.5"]
    day_s = args.unplug_s * 1.6 + 6
    rows_def = [
        ("none", lambda: cli_run(tmp, "none", "--speed", "max")),
        ("loss 5 %", lambda: cli_run(tmp, "loss 5 %", "--speed", "max", "--loss", "0.05", *pt)),
        ("loss 20 %", lambda: cli_run(tmp, "loss 20 %", "--speed", "max", "--loss", "0.2", *pt)),
        ("loss 40 %", lambda: cli_run(tmp, "loss 40 %", "--speed", "max", "--loss", "0.4", *pt)),
        ("delay 100 ms", lambda: cli_run(tmp, "delay 100 ms", "--speed", "max", "--delay", "0.1")),
        ("kill + attach", lambda: kill_attach(tmp)),
        (
            "battery 50 %",
            lambda: cli_run(tmp, "battery 50 %", "--speed", "max", "--fault", "uav=0,at=00:30,battery=0.5"),
        ),
        (
            "battery 50 % --replan",
            lambda: cli_run(
                tmp,
                "battery 50 % --replan",
                "--speed",
                "max",
                "--fault",
                "uav=0,at=00:30,battery=0.5",
                "--replan",
            ),
        ),
        (
            f"unplug {args.unplug_s:g} s",
            lambda: cli_run(
                tmp, "unplug", "--speed", f"{4 * 3600 / day_s:.0f}", "--unplug", f"1@01:00={args.unplug_s:g}"
            ),
        ),
        (f"fuzz {args.fuzz_s:g} s (signed)", lambda: fuzz_signed(tmp, args.fuzz_s)),
    ]
    rows = []
    ref = None
    for name, fn in rows_def:
        if args.only and not any(w in name for w in args.only) and name != "none":
            continue
        print(f"... {name}", file=sys.stderr, flush=True)
        row = fn()
        row["fault"] = name
        if name == "none":
            ref = row.get("served")
        rows.append(row)
    print(f"\nplan: {len(SCHED[0])} UAVs, {len(SCHED)} h, demo P2 map, p_min {P_MIN}; logs in {tmp}")
    print("2 shared cores: wall times are noisy; 'msgs lost' = frames the twin put on the wire that the log")
    print("lacks (link-fault drops are counted apart: 'link dropped' datagrams)\n")
    hdr = (
        f"{'fault':<24} {'day done':>8} {'as plan':>7} {'rc':>3} {'missions lost':>13} {'msgs lost':>9} "
        f"{'link dropped':>12} {'served':>7} {'vs none':>7} {'retries':>7} {'wall s':>7}  note"
    )
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        served = r.get("served")
        vs = f"{served / ref * 100:.0f} %" if served is not None and ref else "-"
        print(
            f"{r['fault']:<24} {'yes' if r.get('completed') else 'NO':>8} "
            f"{'yes' if r.get('followed') else 'no':>7} {r['rc']:>3} {r.get('missions_lost', '-')!s:>13} "
            f"{'-' if r.get('msgs_lost') is None else r['msgs_lost']!s:>9} "
            f"{r.get('link_dropped', '-')!s:>12} "
            f"{'-' if served is None else f'{served:.0f}':>7} {vs:>7} {r.get('retries', '-')!s:>7} "
            f"{r['wall_s']:>7.1f}  {r.get('note', '')}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
