"""QGroundControl on its own port: a fleet's client ports pass over 14550, so a run of the bundled
17-UAV plan on the default ports flies beside a ground station holding 14550; a port in use is named
with what usually holds it."""

from __future__ import annotations

import os
import shutil
import textwrap

import pytest

from support import run_in_netns
from uav_twin.twin.emulator.ports import GCS_PORT, client_port, usual_holder


def test_client_ports_pass_over_the_ground_stations_port():
    ports = [client_port(14540, i) for i in range(17)]
    assert GCS_PORT not in ports and len(set(ports)) == 17
    assert ports[:10] == list(range(14540, 14550)) and ports[10:] == list(range(14551, 14558))
    assert [client_port(20000, i) for i in range(5)] == list(range(20000, 20005))
    assert client_port(14550, 0) == 14551
    assert "QGroundControl" in usual_holder(14550) and usual_holder(23456) == ""


@pytest.mark.slow
@pytest.mark.skipif(
    os.geteuid() != 0 or not shutil.which("unshare") or not shutil.which("ip"),
    reason="needs root with unshare and ip (a network namespace of its own for the fixed ports)",
)
def test_a_run_on_the_default_ports_flies_beside_a_socket_holding_14550(tmp_path):
    """In a network namespace of its own (the default ports are fixed): a socket holds 14550, the
    bundled plan's window flies on the default base port; the held socket hears nothing of it; a
    run whose ports include a held one says what usually holds it."""
    script = textwrap.dedent(
        f"""
        import socket, subprocess, sys
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gcs.bind(("127.0.0.1", {GCS_PORT}))
        gcs.setblocking(False)
        r = subprocess.run([sys.executable, "-m", "uav_twin", "run", "--hours", "9-10", "--speed", "max",
                            "--out", "{tmp_path / "day.mcap"}", "--no-progress", "--quiet"],
                           capture_output=True, text=True, timeout=600)
        heard = 0
        try:
            while gcs.recv(65536):
                heard += 1
        except BlockingIOError:
            pass
        print("RC", r.returncode, "HEARD", heard)
        print(r.stderr[-2000:], file=sys.stderr)
        bad = subprocess.run([sys.executable, "-m", "uav_twin", "run", "--base-port", "14549",
                              "--hours", "9-10", "--speed", "max", "--out", "{tmp_path / "b.mcap"}",
                              "--no-progress"],
                             capture_output=True, text=True, timeout=300)
        holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        holder.bind(("127.0.0.1", 14541))
        busy = subprocess.run([sys.executable, "-m", "uav_twin", "run", "--hours", "9-10", "--speed", "max",
                               "--out", "{tmp_path / "c.mcap"}", "--no-progress"],
                              capture_output=True, text=True, timeout=300)
        print("BUSY", busy.returncode, busy.stderr.strip().splitlines()[-1:])
        print("BAD", bad.returncode)
        """
    )
    r = run_in_netns(script, tmp_path, timeout=900)
    out = r.stdout
    assert "RC 0 HEARD 0" in out, out + r.stderr[-3000:]
    assert "BAD 0" in out, out + r.stderr[-3000:]  # 14549 + 17 ports, 14550 passed over
    busy = next(line for line in out.splitlines() if line.startswith("BUSY"))
    assert busy.startswith("BUSY 2") and "14541 is already in use" in busy and "PX4 SITL" in busy, busy
