"""The UDP ports a fleet's vehicles send to (:func:`client_port`), passing over the ports that ground
stations on this machine listen on, and what usually holds a port (:func:`usual_holder`)."""

from __future__ import annotations

#: the port every operator's ground station listens on (QGroundControl, MAVProxy, Mission Planner):
#: a fleet's client ports pass over it, so QGroundControl can stay open beside a run
GCS_PORT = 14550


def client_port(base: int, i: int, avoid: frozenset[int] = frozenset({GCS_PORT})) -> int:
    """The port vehicle ``i`` (0-based) sends to: the ``i``-th port from ``base`` up, passing over the
    ports in ``avoid`` (``base + i`` when none lies in between)."""
    port = base + i
    for a in sorted(avoid):
        if base <= a <= port:
            port += 1
    return port


def usual_holder(port: int) -> str:
    """What usually listens on UDP ``port`` on a ground-station machine ('' when nothing known)."""
    if port == GCS_PORT:
        return "QGroundControl or MAVProxy usually listens there"
    if 14540 <= port <= 14549:
        return "a PX4 SITL's offboard / MAVSDK link or another uav-twin run usually listens there"
    return ""
