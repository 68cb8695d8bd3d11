"""``uav-twin export --qgc DIR | --waypoints DIR PLAN``: every UAV's mission as a QGroundControl plan
file and / or a QGC WPL 110 waypoint file (MAVProxy ``wp load``, Mission Planner)."""

from __future__ import annotations

import argparse
from pathlib import Path

#: flag -> (file suffix, what the files are)
FORMATS = {
    "qgc": (".plan", "QGroundControl plans"),
    "waypoints": (".waypoints", "QGC WPL 110 waypoint files"),
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="write every UAV's mission as a QGroundControl plan (--qgc) or waypoint file (--waypoints)",
        description="Turn the plan into each UAV's mission on the chosen autopilot (the items `uav-twin run` "
        "uploads) and write one file per UAV: a QGroundControl plan file DIR/uav<i>.plan (--qgc, the UAV's "
        "home as the planned home position) and / or a QGC WPL 110 waypoint file DIR/uav<i>.waypoints "
        "(--waypoints, for MAVProxy's `wp load` and Mission Planner; the lines are the items uploaded, "
        "seq 0 included).  Every file is written, or none.",
    )
    p.add_argument("plan", metavar="PLAN.json", help="plan file")
    p.add_argument("--qgc", metavar="DIR", help="folder for the .plan files (made if missing)")
    p.add_argument("--waypoints", metavar="DIR", help="folder for the .waypoints files (made if missing)")
    p.add_argument(
        "--autopilot", choices=("px4", "ardupilot"), default="px4", help="whose mission items (default px4)"
    )
    p.add_argument(
        "--hours", metavar="A-B", help="only hours A..B-1, from the plan's state at A:00 (as run --hours)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import math

    from uav_twin.missions.dialects import BY_NAME, uav_mission
    from uav_twin.missions.plan import load_plan
    from uav_twin.missions.window import parse_hours
    from uav_twin.twin.model.errors import UavTwinError

    targets = {flag: Path(getattr(args, flag)) for flag in FORMATS if getattr(args, flag) is not None}
    if not targets:
        raise UavTwinError("export: nothing to write; give --qgc DIR and / or --waypoints DIR")
    for flag, out in targets.items():
        if out.exists() and not out.is_dir():
            raise UavTwinError(
                f"--{flag} {out}: is a file, not a folder (give a folder for the {FORMATS[flag][0]} files)"
            )
    plan = load_plan(args.plan)
    first, end_s = parse_hours(args.hours, plan.n_hours) if args.hours else (0, plan.n_hours * 3600.0)
    end_hour = math.ceil(end_s / 3600.0)
    dialect = BY_NAME[args.autopilot]
    missions = [uav_mission(plan, uav, dialect, first, end_hour) for uav in range(plan.n_uavs)]
    files: dict[str, dict[str, str]] = {}
    counts: dict[str, list[int]] = {}
    for flag in targets:
        files[flag], counts[flag] = _render(flag, plan, missions, dialect.autopilot)
    folders: dict[Path, tuple[str, dict[str, str]]] = {}
    for flag, out in targets.items():  # both flags may name one folder: its files are all of them
        folders.setdefault(out, (flag, {}))[1].update(files[flag])
    _write_all(folders)
    for flag, out in targets.items():
        for uav, (name, n) in enumerate(zip(files[flag], counts[flag], strict=True)):
            print(f"uav{uav}: {n} items -> {out / name}")
        what = FORMATS[flag][1]
        print(f"export: {len(files[flag])} {what} ({args.autopilot}, hours {first}-{end_hour}) -> {out}")
    return 0


def _render(flag: str, plan, missions: list, autopilot: int) -> tuple[dict[str, str], list[int]]:
    """The files of one format: name -> text, and the number of items in each."""
    import json

    from uav_twin.missions.qgc import plan_document
    from uav_twin.missions.waypoints import waypoints_text

    files: dict[str, str] = {}
    counts: list[int] = []
    for uav, items in enumerate(missions):
        name = f"uav{uav}{FORMATS[flag][0]}"
        if flag == "qgc":
            doc = plan_document(plan, uav, items, autopilot)
            files[name] = json.dumps(doc, indent=4, allow_nan=False) + "\n"
            counts.append(len(doc["mission"]["items"]))
        else:
            files[name] = waypoints_text(items)
            counts.append(len(items))
    return files, counts


def _write_all(targets: dict[Path, tuple[str, dict[str, str]]]) -> None:
    """Write every file of every folder or none: each folder's files go to a staging folder inside it
    first, and are moved into place once every folder is staged; a folder made here is removed again
    when that fails.  ``targets``: folder -> (its flag, file name -> text)."""
    import contextlib
    import errno
    import os
    import shutil
    import tempfile

    from uav_twin.twin.model.errors import UavTwinError
    from uav_twin.twin.model.io import atomic_write_text

    made: list[Path] = []
    stages: dict[Path, str] = {}
    current = next(iter(targets))
    try:
        for current, (_flag, files) in targets.items():
            if not current.exists():
                current.mkdir(parents=True)
                made.append(current)
            stages[current] = tempfile.mkdtemp(prefix=".export-", dir=current)
            for name, text in files.items():
                atomic_write_text(os.path.join(stages[current], name), text)
        for current, (_flag, files) in targets.items():  # what would stop a move, before any move
            for name in files:
                if (current / name).is_dir():
                    raise IsADirectoryError(errno.EISDIR, f"{name} is a folder", str(current / name))
        for current, (_flag, files) in targets.items():
            for name in files:
                os.replace(os.path.join(stages[current], name), current / name)
    except OSError as err:
        for folder in reversed(made):
            shutil.rmtree(folder, ignore_errors=True)
        raise UavTwinError(
            f"--{targets[current][0]} {current}: cannot write there ({err.strerror or err}); "
            "give a writable folder"
        ) from None
    finally:
        for stage in stages.values():
            with contextlib.suppress(OSError):
                shutil.rmtree(stage)
