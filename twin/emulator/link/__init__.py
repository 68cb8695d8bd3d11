"""The vehicle side of the twin's MAVLink link, one module per protocol (as PX4's mavlink module):

* :mod:`~twin.emulator.link.core`: :class:`VehicleLink` (the socket with its link faults and signing,
  receive and send, the heartbeat, wall-clock ticks) and :class:`FleetHost`;
* :mod:`~twin.emulator.link.dispatch`: parsing a datagram, filtering and counting its messages,
  and handing each to its protocol;
* :mod:`~twin.emulator.link.mission`: the mission protocol, its items decoded by
  :mod:`~twin.emulator.link.mission_items`;
* :mod:`~twin.emulator.link.params`: the parameter protocol;
* :mod:`~twin.emulator.link.commands`: COMMAND_LONG / COMMAND_INT / SET_MODE;
* :mod:`~twin.emulator.link.telemetry`: the frames a vehicle sends about itself and their queue, built
  by :mod:`~twin.emulator.link.messages` (system, position and power messages);
* :mod:`~twin.emulator.link.streams`: the stream scheduler.
"""

from uav_twin.twin.emulator.link.core import HEARTBEAT_PERIOD_S, FleetHost, VehicleLink

__all__ = ["HEARTBEAT_PERIOD_S", "FleetHost", "VehicleLink"]
