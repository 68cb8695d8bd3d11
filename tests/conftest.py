"""The suite runs on two pytest-xdist workers (``make test``: ``-n 2 --dist loadgroup``).

The tests marked ``sitl`` (and every case of ``tests/conformance/``) fly SITL builds: they run one
after another in one worker (group ``sitl``), so at most one set of autopilots takes the host's CPU at
a time and PX4's fixed instance ports (14540 + i, 18570 + i) are never asked for twice; every other
test draws its ports at random (``support.free_base_port``) and runs in either worker beside them,
which is the busy host the SITL cases are paced for (their waits run on the vehicles' own clocks)."""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("sitl") is not None or "conformance" in item.path.parts:
            item.add_marker(pytest.mark.xdist_group("sitl"))
