"""``uav-twin calibrate LOG [LOG ...] --out FILE``: the airframe of the energy model fitted to flight logs;
``uav-twin calibrate --mission --out cal.plan.json``: the calibration flight to log first."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="fit the energy model's airframe (weight, rotor, P_static) to a vehicle's flight logs",
        description="Split each log (a uav-twin .mcap, an ArduPilot DataFlash .bin or a PX4 .ulg) into "
        "phases (ground, hover at each level, climb, descent, level flight), fit the airframe fields of "
        "Eq. 2-3 that power identifies (weight_n from climbs and descents, rotor_radius from level flight, "
        "p_static from hover; the rest stay the scenario's) to the measured electrical power by bounded "
        "least squares, and write the scenario with the fitted airframe (and the battery capacity where "
        "the log states it).  With --mission: write the calibration flight instead, a plan (plan.json) "
        "that hovers at the scenario's levels, climbs and descends at its speeds and flies a level leg, "
        "for 'uav-twin run --plan' to fly (--sitl, --connect) and then this command to fit.",
    )
    p.add_argument("logs", nargs="*", metavar="LOG", help="flight logs (.mcap, .bin, .ulg)")
    p.add_argument(
        "--out",
        required=True,
        metavar="FILE",
        help="the fitted scenario to write (.toml or .json); with --mission the plan (.json)",
    )
    p.add_argument(
        "--scenario",
        help="the scenario whose other sections the fit keeps, or whose levels and speeds the "
        "calibration flight flies (default: the paper's)",
    )
    p.add_argument(
        "--mission",
        action="store_true",
        help="write the calibration flight plan to --out (no LOG): one UAV, take-off and a level leg to "
        "the serving level at 01:00, the charging level at 02:00, the landing at 03:00",
    )
    p.add_argument(
        "--fix",
        metavar="NAME[,NAME]",
        help="airframe fields to keep at the scenario's values (weight_n, rotor_radius, p_static; "
        "default: none, all three fitted)",
    )
    p.add_argument(
        "--json", action="store_true", help="print phases, residuals and fitted parameters as JSON"
    )
    p.add_argument("--report", metavar="FILE.png", help="write a figure of measured vs modelled power")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from uav_twin.tools.calib_logs import read_flights
    from uav_twin.tools.calibrate import fit_flights, fit_json, write_fit
    from uav_twin.twin.model.errors import UavTwinError
    from uav_twin.twin.model.scenario import load_scenario

    out = Path(args.out)
    if args.mission:
        return _mission(args, out)
    if not args.logs:
        raise UavTwinError("calibrate: give the flight logs to fit (LOG ...), or --mission for the flight")
    if out.is_dir() or out.suffix.lower() not in (".toml", ".json"):
        raise UavTwinError(f"--out {out}: expected a scenario file name ending .toml or .json")
    report = Path(args.report) if args.report else None
    if report is not None and report.suffix.lower() != ".png":
        raise UavTwinError(f"--report {report}: expected a .png file name")
    for flag, path in (("--out", out), ("--report", report)):
        if path is not None and not path.parent.is_dir():
            raise UavTwinError(f"{flag} {path}: no folder {path.parent}; create it or write elsewhere")
    base = load_scenario(args.scenario)
    flights = [f for log in args.logs for f in read_flights(log)]
    fix = {n.strip() for n in (args.fix or "").split(",") if n.strip()}
    fit = fit_flights(flights, base, fix)
    if report is not None:  # the figure first: a scenario is written only beside its report
        from uav_twin.tools.calib_report import write_report

        write_report(fit, report)
    write_fit(fit, out)
    if args.json:
        print(json.dumps(fit_json(fit, out), indent=2))
    else:
        for name, v in fit.values.items():
            print(f"airframe.{name} = {v:.6g} ± {fit.sigma[name]:.2g} (was {fit.initial[name]:.6g})")
        print(f"wrote {out}" + (f" and {report}" if report else ""))
    return 0


def _mission(args: argparse.Namespace, out: Path) -> int:
    """``--mission``: the calibration flight's plan written to ``out``; how to fly it printed."""
    from uav_twin.tools.calib_mission import calibration_plan, mission_window
    from uav_twin.twin.model.errors import UavTwinError
    from uav_twin.twin.model.scenario import load_scenario

    if args.logs:
        raise UavTwinError("calibrate --mission writes a flight plan: leave out the LOG files")
    if args.fix or args.report or args.json:
        raise UavTwinError("calibrate --mission: --fix, --report and --json belong to a fit; leave them out")
    if out.is_dir() or out.suffix.lower() != ".json":
        raise UavTwinError(f"--out {out}: expected a plan file name ending .json (e.g. cal.plan.json)")
    if not out.parent.is_dir():
        raise UavTwinError(f"--out {out}: no folder {out.parent}; create it or write elsewhere")
    plan = calibration_plan(load_scenario(args.scenario))
    plan.save(out)
    s = plan.scenario
    print(
        f"wrote {out}: one UAV, climbs at {s.airframe.v_up:g} m/s to {s.levels.serve:g} m, a level leg at "
        f"{s.airframe.v_lv:g} m/s, hovers there, climbs to {s.levels.charge:g} m, hovers, descends at "
        f"{s.airframe.v_dn:g} m/s and lands"
    )
    low = min(min(row) for row in plan.predicted["battery_wh"])
    if low <= 0.0:
        print(
            f"note: {s.battery.capacity_wh:g} Wh runs empty on this airframe before the landing: the twin "
            "would land early (a real vehicle flies on its own battery)",
            file=sys.stderr,
        )
    hours = mission_window(plan)
    print(
        f"fly it:  uav-twin run --plan {out} --hours {hours} --out cal.mcap "
        "[--sitl ardupilot | --connect URL]"
    )
    print("fit it:  uav-twin calibrate cal.mcap --out fitted.toml")
    return 0
