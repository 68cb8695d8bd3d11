"""MAVProxy (1.8.75, headless, its default modules) against ``uav-twin twin``: no fence breach on
connect (SYS_STATUS: no fence, reported healthy), the parameters come by PARAM_REQUEST_LIST at once
(the twin NAKs MAVLink FTP), and a parameter reads back."""

from __future__ import annotations

import select
import subprocess
import time
from pathlib import Path

import pytest

from support import MAVPROXY, free_base_port, start_mavproxy, stop_mavproxy, twin_argv

pytestmark = pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed (pip install MAVProxy)")


def _read_until(proc: subprocess.Popen, needle: str, timeout: float, seen: list[str]) -> bool:
    """Read ``proc``'s stdout lines into ``seen`` until one holds ``needle`` (False after ``timeout``)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()  # type: ignore[union-attr]
            if not line:
                return False
            seen.append(line)
            if needle in line:
                return True
    return False


def test_mavproxy_connects_and_reads_parameters(tmp_path: Path) -> None:
    base = free_base_port(1)
    scenario = tmp_path / "scenario.toml"
    scenario.write_text("")
    twin = subprocess.Popen(twin_argv(1, base, scenario, "--speed", "10"), stdout=subprocess.DEVNULL)
    mp = start_mavproxy(f"udpin:127.0.0.1:{base}", tmp_path)
    seen: list[str] = []
    try:
        assert _read_until(mp, "Received", 30.0, seen), "".join(seen)
        for _ in range(10):  # a command typed while MAVProxy is still busy may go unread: type it again
            mp.stdin.write("param show MIS_TAKEOFF_ALT\n")  # type: ignore[union-attr]
            mp.stdin.flush()  # type: ignore[union-attr]
            if _read_until(mp, "MIS_TAKEOFF_ALT", 3.0, seen):
                break
        assert "MIS_TAKEOFF_ALT" in seen[-1], "".join(seen)
        assert seen[-1].split()[-1] == "2.5"
        _read_until(mp, "never", 1.0, seen)  # what else it says on the way
        text = "".join(seen)
        assert "fence breach" not in text and "FTP: request timed out" not in text, text
    finally:
        stop_mavproxy(mp)
        twin.terminate()
        try:
            twin.wait(10)
        except subprocess.TimeoutExpired:
            twin.kill()
            twin.wait(5)
