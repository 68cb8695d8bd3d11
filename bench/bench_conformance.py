"""Benchmark: the conformance suite's agreement, cases passed / cases per personality.

Runs pytest on ``tests/conformance`` (or the files named) with a JUnit XML report, and counts each
case under the personality it compares: a case parametrised ``[px4]`` / ``[ardupilot]``, or a
module of one autopilot (``test_px4_*``, ``test_ap_*``).  A skipped case (no SITL build) counts as
neither passed nor a case, and is reported.  SITL builds are found as the suite finds them
(``UAV_TWIN_SITL_DIR``, else the workspace's ``shared/sitl``).  Usage::

    .venv/bin/python bench/bench_conformance.py [tests/conformance/test_gcs_answers.py ...] [-k EXPR]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))  # the tests' support module: it names the workspace's SITL builds

import support  # noqa: E402, F401

PERSONALITIES = ("px4", "ardupilot")


def personality(case: str, module: str) -> str:
    """The personality a case compares: its ``[px4]`` / ``[ardupilot]`` parameter, else its module's."""
    for p in PERSONALITIES:
        if case.endswith(f"[{p}]"):
            return p
    leaf = module.rsplit(".", 1)[-1]
    return "px4" if leaf.startswith("test_px4") else "ardupilot" if leaf.startswith("test_ap") else "both"


def count(junit: Path, failed: list[str] | None = None) -> dict[str, Counter]:
    """{personality: Counter(passed=, failed=, skipped=)} of a JUnit XML report; the names of the
    failed cases are appended to ``failed``."""
    out: dict[str, Counter] = {}
    for tc in ET.parse(junit).getroot().iter("testcase"):
        who = personality(tc.get("name", ""), tc.get("classname", ""))
        outcome = "passed"
        for child in tc:
            if child.tag in ("failure", "error"):
                outcome = "failed"
            elif child.tag == "skipped":
                outcome = "skipped"
        out.setdefault(who, Counter())[outcome] += 1
        if outcome == "failed" and failed is not None:
            failed.append(f"{tc.get('classname', '')}::{tc.get('name', '')}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("paths", nargs="*", default=["tests/conformance"], help="test files or folders")
    ap.add_argument("-k", default="", help="pytest -k expression")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        junit = Path(tmp) / "junit.xml"
        cmd = [
            sys.executable,
            "-m",
            "pytest",
            "-p",
            "no:cacheprovider",
            "-q",
            f"--junitxml={junit}",
            *args.paths,
        ]
        if args.k:
            cmd += ["-k", args.k]
        t0 = time.monotonic()
        subprocess.run(cmd, cwd=ROOT, check=False, stdout=subprocess.DEVNULL)
        wall = time.monotonic() - t0
        if not junit.exists():
            print(
                "bench_conformance: pytest wrote no report (see its output: run the same paths with pytest)"
            )
            return 2
        failed: list[str] = []
        counts = count(junit, failed)
    print(f"conformance suite ({' '.join(args.paths)}), {wall:.0f} s wall")
    print(f"{'personality':<12} {'passed / cases':>15} {'skipped':>8}")
    for who, c in sorted(counts.items()):
        cases = c["passed"] + c["failed"]
        print(f"{who:<12} {c['passed']:>7} / {cases:<7} {c['skipped']:>8}")
    for name in failed:
        print(f"failed: {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
