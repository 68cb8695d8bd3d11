"""P2: users per hour, serving-UAV placement, association and the hourly served-users mapping.

``compute_mapping(scenario)`` gives the :class:`twin.model.mapping.ServiceMap`;
``default_mapping()`` loads the shipped one for the default scenario.
"""

from __future__ import annotations

from pathlib import Path

from uav_twin.twin.model.mapping import ServiceMap, load_mapping

DEFAULT_MAPPING_PATH = Path(__file__).resolve().parent.parent / "data" / "default_mapping.json"


def default_mapping() -> ServiceMap:
    """The shipped mapping of the default scenario (N = 17, m = 0..17)."""
    return load_mapping(DEFAULT_MAPPING_PATH)


__all__ = ["DEFAULT_MAPPING_PATH", "default_mapping"]
