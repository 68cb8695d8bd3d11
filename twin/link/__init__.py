"""The vehicle side of the twin's MAVLink link, one module per protocol (as PX4's mavlink module):

* :mod:`~twin.link.core`: :class:`VehicleLink` (socket, link faults, signing, receive / send,
  dispatch to the protocols, heartbeat, wall-clock ticks) and :class:`FleetHost`;
* :mod:`~twin.link.mission`: the mission protocol;
* :mod:`~twin.link.params`: the parameter protocol;
* :mod:`~twin.link.commands`: COMMAND_LONG / COMMAND_INT / SET_MODE;
* :mod:`~twin.link.streams`: the telemetry builders and the stream scheduler.
"""

from uav_twin.twin.link.core import HEARTBEAT_PERIOD_S, FleetHost, VehicleLink
from uav_twin.twin.link.streams import STREAMS

__all__ = ["HEARTBEAT_PERIOD_S", "STREAMS", "FleetHost", "VehicleLink"]
