"""Benchmark: the energy model fitted on ArduCopter SITL predicts a held-out flight's energy.

1. The calibration flight (``uav-twin calibrate --mission``: one UAV, take-off and a level leg to the
   serving level, hover, the climb to the charging level, hover, the descent and landing) flown on
   ArduCopter SITL (``run --sitl ardupilot --hours 1-3:MM``).
2. ``uav-twin calibrate`` on its MCAP: the fitted airframe.
3. A held-out window of another plan (2 UAVs, other levels: take-off, level leg and hover at the serving
   level, a hover at the charging level, a descent) flown on SITL.
4. Per UAV of the held-out window: the vehicle's measured consumption (its BATTERY_STATUS / SYS_STATUS
   counters, :class:`missions.shadow.EnergyMeter`) against the energy model over its flown trajectory
   (:class:`missions.shadow.EnergyShadow`) on the fitted airframe and on the paper's; the error of each.

Run as a script::

    .venv/bin/python bench/bench_calibrate.py [--held-out 1-1:20] [--out DIR]

The SITL build is found as ``uav-twin run --sitl`` finds it (``UAV_TWIN_SITL_DIR``; the workspace's
``shared/sitl`` when that is unset, through the tests' support module).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' support module

from support import free_base_port
from uav_twin.missions.config import HEADLESS, RunConfig, SitlConfig
from uav_twin.missions.demo import demo_plan
from uav_twin.missions.executor import run_plan
from uav_twin.missions.mcaplog import LogReader
from uav_twin.missions.plan import Plan
from uav_twin.missions.shadow import EnergyMeter, EnergyShadow
from uav_twin.missions.summary import day_epoch_ns
from uav_twin.missions.window import parse_hours
from uav_twin.tools.calib_logs import read_flights
from uav_twin.tools.calib_mission import calibration_plan, mission_window
from uav_twin.tools.calibrate import fit_flights, write_fit
from uav_twin.twin.model.scenario import Scenario, load_scenario

# the held-out plan: uav0 takes off at 01:00 to serve, uav1 hovers at the charging level, then comes down
HELD_OUT_SCHED = [[0, 2], [1, 2], [1, 1], [0, 0]]
HELD_OUT_LEVELS = {"levels.serve": 50.0, "levels.charge": 120.0}
ON_GROUND = 1  # MAV_LANDED_STATE_ON_GROUND


def fly(plan: Plan, out: Path, hours: str) -> float:
    """``plan``'s window ``hours`` flown on ArduCopter SITL into ``out``; returns the wall seconds."""
    first, end_s = parse_hours(hours, plan.n_hours)
    cfg = RunConfig(
        base_port=free_base_port(plan.n_uavs),
        first_hour=first,
        end_s=end_s,
        sitl=SitlConfig(autopilot="ardupilot"),
        output=HEADLESS,
    )
    t0 = time.monotonic()
    res = run_plan(plan, out, cfg)
    if not res.summary["totals"]["schedule_followed"]:
        print(f"warning: {out.name}: the schedule was not followed", file=sys.stderr)
    return time.monotonic() - t0


def window_energy(log: Path, plan: Plan, models: dict[str, Scenario], t0_s: float, t1_s: float) -> list[dict]:
    """Per UAV of ``log``: the consumption it measured from ``t0_s`` to ``t1_s`` (sim s since 00:00), and
    each model's (name -> scenario) over its flown trajectory, Wh."""
    epoch = day_epoch_ns(plan)
    n = plan.n_uavs
    meters = [EnergyMeter(t0_s, t1_s) for _ in range(n)]
    shadows = {k: [EnergyShadow(s, s.battery.capacity_wh, t0_s) for _ in range(n)] for k, s in models.items()}
    ground = [True] * n
    reader = LogReader(log)
    for cid, t_ns, data in reader.records():
        parts = reader.channels[cid][0].split("/")
        if len(parts) != 4 or parts[2] != "mavlink":
            continue
        i, name, t = int(parts[1][3:]), parts[3], (t_ns - epoch) / 1e9
        if name == "BATTERY_STATUS":
            meters[i].battery_status(t, json.loads(data))
        elif name == "SYS_STATUS":
            meters[i].sys_status(t, json.loads(data))
        elif name == "EXTENDED_SYS_STATE":
            ground[i] = json.loads(data)["landed_state"] == ON_GROUND
        elif name == "GLOBAL_POSITION_INT" and t <= t1_s:
            d = json.loads(data)
            vh = (d["vx"] ** 2 + d["vy"] ** 2) ** 0.5 / 100.0
            for sh in shadows.values():
                sh[i].sample(t, d["relative_alt"] / 1000.0, -d["vz"] / 100.0, vh, ground[i])
    return [
        {"uav": i, "vehicle_wh": meters[i].used_wh, **{k: sh[i].drawn_wh for k, sh in shadows.items()}}
        for i in range(n)
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--held-out", default="1-1:20", help="the held-out window (run --hours)")
    ap.add_argument("--out", help="folder for the logs and the fitted scenario (default: a temporary one)")
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="bench_calibrate_"))
    out.mkdir(parents=True, exist_ok=True)
    paper = load_scenario(None)

    cal = calibration_plan(paper)
    hours = mission_window(cal)
    wall = fly(cal, out / "cal.mcap", hours)
    print(f"calibration flight: ArduCopter SITL, --hours {hours}, {wall:.0f} s wall")
    fit = fit_flights(read_flights(out / "cal.mcap"), paper, set())
    write_fit(fit, out / "fitted.toml")
    for name, v in fit.values.items():
        print(f"  airframe.{name} = {v:.5g} ± {fit.sigma[name]:.2g} (paper {fit.initial[name]:.5g})")
    fitted = load_scenario(out / "fitted.toml")

    held = demo_plan(HELD_OUT_SCHED, spread_m=150.0, **HELD_OUT_LEVELS)
    wall = fly(held, out / "held.mcap", args.held_out)
    print(f"held-out window: 2 UAVs, levels 50 / 120 m, --hours {args.held_out}, {wall:.0f} s wall")
    first, end_s = parse_hours(args.held_out, held.n_hours)
    rows = window_energy(out / "held.mcap", held, {"fitted": fitted, "paper": paper}, first * 3600.0, end_s)
    print("uav  measured Wh  fitted Wh (error)   paper Wh (error)")
    tot = {"vehicle_wh": 0.0, "fitted": 0.0, "paper": 0.0}
    for r in rows:
        v = r["vehicle_wh"]
        for k in tot:
            tot[k] += r[k]
        print(
            f"{r['uav']:>3}  {v:>10.2f}  {r['fitted']:>9.2f} ({(r['fitted'] - v) / v * 100:+6.1f} %)"
            f"  {r['paper']:>8.2f} ({(r['paper'] - v) / v * 100:+6.1f} %)"
        )
    v = tot["vehicle_wh"]
    print(
        f"all  {v:>10.2f}  {tot['fitted']:>9.2f} ({(tot['fitted'] - v) / v * 100:+6.1f} %)"
        f"  {tot['paper']:>8.2f} ({(tot['paper'] - v) / v * 100:+6.1f} %)   (target: fitted within 5 %)"
    )
    print(f"logs and fitted.toml in {out}")


if __name__ == "__main__":
    main()
