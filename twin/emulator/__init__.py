"""The MAVLink 2 fleet emulator: vehicles flying :mod:`uav_twin.twin.model` in simulated time.

* :mod:`~.fleet`: :class:`~.fleet.FleetEmulator`, one UDP link per vehicle, the fleet's clock;
* :mod:`~.vehicle`: one vehicle's motion and battery; :mod:`~.autopilot`: its modes, arming, missions;
* :mod:`~.personality`: how PX4 and ArduPilot differ, in one table; :mod:`~.params`: their parameters;
* :mod:`~.mission`: the mission a vehicle holds; :mod:`~.clock`: simulated time and its pacing;
* :mod:`~.link`: the vehicle side of MAVLink, one module per protocol; :mod:`~.mavcodec`: fast frames;
* :mod:`~.faults`, :mod:`~.netem`, :mod:`~.netproxy`, :mod:`~.signing`: vehicle and link faults, the
  netem proxy, MAVLink 2 signing.
"""
