"""The vehicle side of the twin's MAVLink link, one module per protocol (as PX4's mavlink module):

* :mod:`~twin.emulator.link.core`: :class:`VehicleLink` (socket, link faults, signing, receive / send,
  dispatch to the protocols, heartbeat, wall-clock ticks) and :class:`FleetHost`;
* :mod:`~twin.emulator.link.mission`: the mission protocol;
* :mod:`~twin.emulator.link.params`: the parameter protocol;
* :mod:`~twin.emulator.link.commands`: COMMAND_LONG / COMMAND_INT / SET_MODE;
* :mod:`~twin.emulator.link.streams`: the telemetry builders and the stream scheduler.
"""

from uav_twin.twin.emulator.link.core import HEARTBEAT_PERIOD_S, FleetHost, VehicleLink
from uav_twin.twin.emulator.link.streams import STREAMS

__all__ = ["HEARTBEAT_PERIOD_S", "STREAMS", "FleetHost", "VehicleLink"]
