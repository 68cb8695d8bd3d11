"""``make test`` runs the suite in two parts: every test but those marked ``sitl`` on three
pytest-xdist workers (``-n 3 -m "not sitl"``: on two cores a third worker fills the time the others
wait on a vehicle's clock or a child process), then the ``sitl`` tests, which fly SITL builds, one
after another (``-m sitl``).  A SITL build beside a busy pytest worker runs slower than the
speed-up its fleet was given for (PX4 SIH, not in lockstep, then times its own sensors out), and
PX4's instance ports (14540 + i, 18570 + i) are fixed; every other test draws its ports at random
(``support.free_base_port``).  Under pytest-xdist the ``sitl`` tests also share one worker (group
``sitl``)."""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("sitl") is not None:
            item.add_marker(pytest.mark.xdist_group("sitl"))
