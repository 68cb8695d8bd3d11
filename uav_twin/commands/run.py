"""``uav-twin run``: fly a plan's day on the twin (or on vehicles given with --connect), log it to MCAP."""

from __future__ import annotations

import argparse
import signal
import sys
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uav_twin.commands.common import add_fault_args, add_quiet, link_faults
from uav_twin.commands.sitl import add_bringup_wall, add_sitl_build_args, add_sitl_nice
from uav_twin.missions.config import (
    ON_STOP,
    SITL_AUTOPILOTS,
    TWIN_AUTOPILOTS,
    TWIN_TIMINGS,
    LinkConfig,
    RunConfig,
    TwinConfig,
)

if TYPE_CHECKING:
    from uav_twin.missions.config import FaultConfig
    from uav_twin.missions.plan import Plan
    from uav_twin.twin.model.scenario import Scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="fly a plan's day on the twin (or --connect vehicles), log it to MCAP, print the summary",
        description="Upload every UAV's mission, start it, watch the day against the plan's prediction, "
        "log every MAVLink message to MCAP (for Foxglove) and write summary.json beside the log. "
        "SIGINT/SIGTERM end the day cleanly (see --on-stop); exit 0 flown as planned, 1 not, 2 bad input, "
        "3 a link or vehicle failed (left on the ground while the rest flew, or none could fly), 130/143 "
        "stopped by SIGINT/SIGTERM.",
    )
    p.add_argument("--plan", metavar="PLAN.json", help="plan file (default: the bundled default plan)")
    p.add_argument(
        "--out", metavar="LOG.mcap", default=None, help="MCAP log to write (default: runs/<plan>.mcap)"
    )
    p.add_argument(
        "--speed",
        default=f"{RunConfig.speed:g}",
        help=f"simulated seconds per wall second, or 'max' (default {RunConfig.speed:g})",
    )
    p.add_argument(
        "--connect",
        nargs="+",
        metavar="URL",
        help="attach to running vehicles instead of the embedded twin, one UDP listen URL per UAV "
        "(udpin://0.0.0.0:14540 ...)",
    )
    p.add_argument(
        "--attach",
        action="store_true",
        help="the vehicles already fly this plan (e.g. after a killed run): rebuild their state from them, "
        "re-upload only missions they do not hold, continue logging into --out",
    )
    p.add_argument(
        "--base-port",
        type=int,
        default=RunConfig.base_port,
        help="embedded twin: vehicle i talks to base+i, passing over 14550 (the ground stations' port) and "
        "--gcs-out's port",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=LinkConfig.answer_timeout_s,
        help=f"seconds to wait for a vehicle's first HEARTBEAT ({LinkConfig.answer_timeout_s:g})",
    )
    p.add_argument(
        "--protocol-timeout",
        type=float,
        default=LinkConfig.protocol_timeout_s,
        metavar="S",
        help=f"wall seconds per mission/command protocol step before a retry, at most "
        f"({LinkConfig.protocol_timeout_s:g}, the protocol's default; mission and parameter steps wait less "
        "once the link's round trip is measured)",
    )
    p.add_argument(
        "--upload-deadline",
        type=float,
        metavar="S",
        help="wall seconds per vehicle for its mission upload, whole restarts included, before it is left on "
        "the ground (default: from its mission's size and the link's measured loss and round trip, >= 30)",
    )
    p.add_argument(
        "--on-stop",
        choices=ON_STOP,
        default=RunConfig.on_stop,
        help=f"on SIGINT/SIGTERM every UAV lands or holds (default {RunConfig.on_stop})",
    )
    p.add_argument("--signing-key", metavar="FILE", help="sign everything sent (MAVLink 2 signing, key file)")
    p.add_argument(
        "--gcs-out",
        metavar="udp:HOST:PORT",
        default=LinkConfig.gcs_out,
        help="a live view: mirror every vehicle's MAVLink, as it comes, to a ground station there (e.g. "
        "udp:127.0.0.1:14550 for QGroundControl): the whole fleet, each under its own system id; what it "
        "sends back is dropped unless --gcs-control (default: none)",
    )
    p.add_argument(
        "--gcs-control",
        action="store_true",
        default=LinkConfig.gcs_control,
        help="pass what the --gcs-out ground station sends (commands, parameter and mission requests) on "
        "to the vehicles it names",
    )
    g = p.add_argument_group(
        "faults of the embedded twin (not with --connect: give them to `uav-twin twin` there)"
    )
    add_fault_args(g)
    g.add_argument(
        "--unplug",
        action="append",
        default=[],
        metavar="UAV@HH:MM=S",
        help="vehicle UAV's link silent for S wall seconds from simulated HH:MM, e.g. 1@01:30=30; repeatable",
    )
    p.add_argument(
        "--replan",
        nargs="?",
        const="exact",
        choices=REPLANNERS,
        help="when the measured state breaks the rest of the plan, re-plan the remaining hours from it "
        "and upload the changed missions (without: report which constraint breaks and when); 'exact' "
        "(the default): the exact planner (seconds), 'actor': a trained actor's decisions from that "
        "state (milliseconds); the greedy rule from the same state is the other candidate of both",
    )
    p.add_argument(
        "--replan-model",
        metavar="DIR",
        help="with --replan actor: the model folder (default: the shipped model that plans the plan's "
        "scenario, the paper's model or the generalist 'family')",
    )
    p.add_argument(
        "--energy-model",
        metavar="FILE",
        help="judge the flight's energy by this scenario's airframe (a fitted one: uav-twin calibrate) "
        "instead of the plan's: every vehicle gets the energy shadow on it; the plan stays",
    )
    p.add_argument(
        "--energy-tol",
        type=float,
        default=RunConfig.energy_tol_frac,
        metavar="SHARE",
        help="warn when a vehicle's measured consumption parts from the energy model's by more than this "
        f"share of the model's (default {RunConfig.energy_tol_frac:g})",
    )
    g = p.add_argument_group("real autopilots (SITL)")
    g.add_argument(
        "--sitl",
        choices=SITL_AUTOPILOTS,
        help="fly on one SITL vehicle per UAV (ArduCopter or PX4 SIH) instead of the twin, each at its home",
    )
    add_sitl_build_args(g)
    g.add_argument(
        "--sitl-speed",
        type=float,
        metavar="X",
        help=(
            "SITL speed-up (default: what the cores free at the start sustain for the fleet, measured; "
            "ArduCopter up to 50, PX4 up to 10)"
        ),
    )
    add_sitl_nice(g)
    add_bringup_wall(g)
    p.add_argument(
        "--twin-autopilot",
        choices=TWIN_AUTOPILOTS,
        default=TwinConfig.autopilot,
        help=f"the autopilot the embedded twin claims and behaves as (default {TwinConfig.autopilot})",
    )
    p.add_argument(
        "--twin-timing",
        choices=TWIN_TIMINGS,
        default=TwinConfig.timing,
        help="how long the embedded twin's moves take: ideal (distance / speed, the plan's) or "
        "autopilot (plus the spin-up, settling and landing start measured on that autopilot's SITL build); "
        f"default {TwinConfig.timing}",
    )
    p.add_argument(
        "--twin-shards",
        type=int,
        default=TwinConfig.shards,
        metavar="K",
        help="run the embedded twin as K processes, each flying a share of the fleet on its own core "
        f"(default {TwinConfig.shards}: one process beside the executor's)",
    )
    p.add_argument(
        "--hours",
        metavar="A-B",
        help="fly the window from A:00 (from the plan's state then) to B (H or H:MM), e.g. 5-8 or 5-5:20",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_quiet(p)
    p.set_defaults(func=run)


def default_plan_path() -> Path:
    return Path(str(resources.files("uav_twin").joinpath("data/default_plan.json")))


REPLANNERS = ("exact", "actor")


def make_replanner(args: argparse.Namespace, plan: Plan) -> Any:
    """``--replan [exact|actor]`` (with ``--replan-model DIR``) as the executor's re-planner, or None;
    an actor that does not fit the plan is one line, exit 2, before anything flies."""
    from uav_twin.twin.model.errors import UavTwinError

    if args.replan_model and args.replan != "actor":
        raise UavTwinError("--replan-model DIR is the actor's: give --replan actor too")
    if args.replan is None:
        return None
    if args.replan == "exact":
        from uav_twin.policies.replan import replan_rest_of_day

        return replan_rest_of_day
    from uav_twin.policies.common.problem import problem_from_tables
    from uav_twin.policies.planners import SHIPPED_MODELS, model_folder
    from uav_twin.policies.replan import ActorReplanner, shipped_model

    problem = problem_from_tables(plan.scenario, plan.served_users, plan.total_users)
    model = args.replan_model
    if model is None:
        return ActorReplanner(problem, shipped_model(problem))
    if model not in SHIPPED_MODELS and not Path(model).is_dir():
        raise UavTwinError(f"--replan-model {model}: no such model folder (train one with 'uav-twin train')")
    return ActorReplanner(problem, Path(model_folder(model)))


def run(args: argparse.Namespace) -> int:
    from uav_twin.missions.config import StopRequest
    from uav_twin.missions.executor import run_plan
    from uav_twin.missions.plan import load_plan
    from uav_twin.twin.model.errors import UavTwinError

    plan_path = Path(args.plan) if args.plan else default_plan_path()
    plan = load_plan(plan_path)
    cfg = run_config(args, plan)
    replanner = make_replanner(args, plan)
    out = Path(args.out) if args.out else Path("runs") / f"{plan_path.stem}.mcap"
    if out.suffix.lower() != ".mcap":
        raise UavTwinError(f"--out {out}: expected a .mcap file name")
    stop = StopRequest()

    def on_signal(signum: int, _frame: object) -> None:
        if stop.is_set():  # a second signal: abort now
            raise KeyboardInterrupt
        stop.set(signal.Signals(signum).name)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        res = run_plan(plan, out, cfg, stop=stop, replanner=replanner)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    from uav_twin.tools.foxglove_layout import write_log_layout

    layout = write_log_layout(res.log_path, res.log_path.with_suffix(".layout.json"))
    if not cfg.output.quiet:
        print(f"Foxglove layout: {layout} (open the log in Foxglove, then Import layout)")
    t = res.summary["totals"]
    if not cfg.output.quiet and res.warnings:
        print(f"uav-twin run: {len(res.warnings)} warning(s), all in the log's /events", file=sys.stderr)
    if stop.is_set():
        return 128 + int(getattr(signal, stop.reason, signal.SIGINT))
    if res.summary["run"].get("vehicle_failures"):
        return 3  # a link or vehicle failed: it was left on the ground, the rest flew
    # 0: the day was flown as planned (battery deviations are reported, not failures); 1: it was not
    return 0 if t["schedule_followed"] and t["items_missed"] == 0 else 1


def run_config(args: argparse.Namespace, plan: Plan) -> RunConfig:
    """The run's config from the flags, checked as it is built (one line on bad input)."""
    from uav_twin.missions.config import OutputConfig, SitlConfig
    from uav_twin.missions.window import parse_hours
    from uav_twin.twin.emulator.clock import parse_speed

    key = None
    if args.signing_key:
        from uav_twin.twin.emulator.signing import load_key

        key = load_key(args.signing_key)
    first_hour, end_s = parse_hours(args.hours, plan.n_hours) if args.hours else (0, None)
    cfg = RunConfig(
        speed=parse_speed(args.speed),
        base_port=args.base_port,
        connect=tuple(args.connect) if args.connect else None,
        attach=args.attach,
        on_stop=args.on_stop,
        first_hour=first_hour,
        end_s=end_s,
        link=LinkConfig(
            protocol_timeout_s=args.protocol_timeout,
            upload_deadline_s=args.upload_deadline,
            answer_timeout_s=args.timeout,
            signing_key=key,
            gcs_out=args.gcs_out,
            gcs_control=args.gcs_control,
        ),
        faults=_fault_config(args, plan),
        sitl=SitlConfig(
            autopilot=args.sitl,
            dir=args.sitl_dir,
            bin=args.sitl_bin,
            params=args.sitl_params,
            speed=args.sitl_speed,
            nice=args.sitl_nice,
            bringup_wall_s=args.bringup_wall,
        ),
        twin=TwinConfig(shards=args.twin_shards, autopilot=args.twin_autopilot, timing=args.twin_timing),
        output=OutputConfig(progress=not args.no_progress, quiet=args.quiet),
        energy_model=_energy_model(args.energy_model),
        energy_tol_frac=args.energy_tol,
    )
    cfg.check_plan(plan)
    return cfg


def _energy_model(path: str | None) -> Scenario | None:
    """The scenario ``--energy-model`` names (one line when it is not one)."""
    if path is None:
        return None
    from uav_twin.twin.model.errors import UavTwinError
    from uav_twin.twin.model.scenario import load_scenario

    try:
        return load_scenario(path)
    except UavTwinError as err:
        raise UavTwinError(f"--energy-model: {err}") from None


def _fault_config(args: argparse.Namespace, plan: Plan) -> FaultConfig:
    """The fault flags of the embedded twin (one-line UavTwinError on bad input)."""
    from uav_twin.missions.config import FaultConfig, Unplug
    from uav_twin.twin.emulator.faults import VehicleFault, apply_clouds, parse_index_list, parse_time_of_day
    from uav_twin.twin.model.errors import UavTwinError

    lf = link_faults(args)
    faulty = parse_index_list(args.faulty_uavs, "--faulty-uavs") if args.faulty_uavs else None
    unplugs = []
    for spec in args.unplug:
        who, at_sep, rest = spec.partition("@")
        when, eq, secs = rest.partition("=")
        try:
            uav, wall_s = int(who), float(secs)
        except ValueError:
            raise UavTwinError(f"--unplug {spec!r}: expected UAV@HH:MM=SECONDS, e.g. 1@01:30=30") from None
        if not at_sep or not eq or not 0 < wall_s <= 3600 or uav < 0:
            raise UavTwinError(f"--unplug {spec!r}: expected UAV@HH:MM=SECONDS (0 < SECONDS <= 3600)")
        unplugs.append(Unplug(uav, parse_time_of_day(when), wall_s))
    twin_scenario = None
    if args.cloud:
        sc = plan.scenario
        cf = apply_clouds(tuple(sc.solar.cloud_factor), plan.n_hours, args.cloud)
        twin_scenario = sc.override(**{"solar.cloud_factor": cf})
    return FaultConfig(
        link=lf,
        faulty_uavs=faulty,
        seed=args.fault_seed,
        vehicle=tuple(VehicleFault.parse(spec) for spec in args.fault),
        unplugs=tuple(unplugs),
        twin_scenario=twin_scenario,
    )
