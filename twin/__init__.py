"""The twin, in two rooms:

* :mod:`uav_twin.twin.model`: the domain model the planners import: the scenario (every physical
  parameter), physics (the one energy model), solar, radio, the P3 objective (:mod:`~.model.evaluate`),
  the P2 mapping, forecasts;
* :mod:`uav_twin.twin.emulator`: the headless MAVLink 2 fleet emulator that flies the model: vehicles,
  their PX4 / ArduPilot personalities, the simulated clock, the vehicle side of the link, link faults.

The emulator imports the model; the model imports nothing of the emulator.
"""
