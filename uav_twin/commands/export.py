"""``uav-twin export --qgc DIR PLAN``: every UAV's mission as a QGroundControl plan file."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="write every UAV's mission as a QGroundControl plan file (DIR/uav<i>.plan)",
        description="Turn the plan into each UAV's mission on the chosen autopilot (the items `uav-twin run` "
        "uploads) and write one QGroundControl plan file per UAV, DIR/uav<i>.plan, with the UAV's home as "
        "the planned home position.  Every file is written, or none.",
    )
    p.add_argument("plan", metavar="PLAN.json", help="plan file")
    p.add_argument("--qgc", required=True, metavar="DIR", help="folder for the .plan files (made if missing)")
    p.add_argument(
        "--autopilot", choices=("px4", "ardupilot"), default="px4", help="whose mission items (default px4)"
    )
    p.add_argument(
        "--hours", metavar="A-B", help="only hours A..B-1, from the plan's state at A:00 (as run --hours)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json
    import math

    from uav_twin.missions.dialects import BY_NAME, uav_mission
    from uav_twin.missions.plan import load_plan
    from uav_twin.missions.qgc import plan_document
    from uav_twin.missions.window import parse_hours
    from uav_twin.twin.model.errors import UavTwinError

    out = Path(args.qgc)
    if out.exists() and not out.is_dir():
        raise UavTwinError(f"--qgc {out}: is a file, not a folder (give a folder for the .plan files)")
    plan = load_plan(args.plan)
    first, end_s = parse_hours(args.hours, plan.n_hours) if args.hours else (0, plan.n_hours * 3600.0)
    end_hour = math.ceil(end_s / 3600.0)
    dialect = BY_NAME[args.autopilot]
    files: dict[str, str] = {}
    counts: list[int] = []
    for uav in range(plan.n_uavs):
        items = uav_mission(plan, uav, dialect, first, end_hour)
        doc = plan_document(plan, uav, items, dialect.autopilot)
        files[f"uav{uav}.plan"] = json.dumps(doc, indent=4, allow_nan=False) + "\n"
        counts.append(len(doc["mission"]["items"]))
    _write_all(out, files)
    for uav, (name, n) in enumerate(zip(files, counts, strict=True)):
        print(f"uav{uav}: {n} items -> {out / name}")
    print(f"export: {len(files)} QGroundControl plans ({args.autopilot}, hours {first}-{end_hour}) -> {out}")
    return 0


def _write_all(folder: Path, files: dict[str, str]) -> None:
    """Write every file into ``folder`` or none: all go to a staging folder inside it first, then are
    moved into place; a folder made here is removed again when that fails."""
    import contextlib
    import os
    import shutil
    import tempfile

    from uav_twin.twin.model.errors import UavTwinError
    from uav_twin.twin.model.io import atomic_write_text

    made = not folder.exists()
    stage = None
    try:
        folder.mkdir(parents=True, exist_ok=True)
        stage = tempfile.mkdtemp(prefix=".export-", dir=folder)
        for name, text in files.items():
            atomic_write_text(os.path.join(stage, name), text)
        for name in files:
            os.replace(os.path.join(stage, name), folder / name)
    except OSError as err:
        if made:
            shutil.rmtree(folder, ignore_errors=True)
        raise UavTwinError(
            f"--qgc {folder}: cannot write there ({err.strerror or err}); give a writable folder"
        ) from None
    finally:
        if stage is not None:
            with contextlib.suppress(OSError):
                shutil.rmtree(stage)
