"""Every message of every link, stamped, logged and handed to the handlers of its name.

:class:`MessageRouter` is the ground station's ``on_message``: it counts the message, gives it the plan's
time (:class:`missions.clocks.VehicleClocks`), logs it to MCAP, and calls the handlers its table holds
for the message's name, in order (a name's handlers are the small subscribers of the run: the vehicle
state, the log's views, the summary feed, the hour gate, the silence and deviation watches).  Messages
the executor makes itself (the energy shadow's ``TWIN_BATTERY``) go through :meth:`publish`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from uav_twin.missions import gcs
from uav_twin.missions.clocks import VehicleClocks
from uav_twin.missions.mcaplog import McapLog

#: a subscriber's handler: (vehicle index, the message's fields, its plan time ns)
Handler = Callable[[int, dict[str, Any], int], None]
Table = dict[str, list[Handler]]
#: a made message to its handlers: (vehicle index, name, fields, plan time ns)
Publish = Callable[[int, str, dict[str, Any], int], None]


class MessageRouter:
    """Stamps, logs and dispatches every message by name (:attr:`table`, set with :meth:`route`)."""

    def __init__(self, clock: VehicleClocks, log: McapLog):
        self.clock, self.log = clock, log
        self.received = 0  # MAVLink messages received
        self._table: Table = {}

    def route(self, table: Table) -> None:
        """Dispatch by ``table`` from now on (the bring-up's, then the day's)."""
        self._table = table

    def on_message(self, lk: gcs.Link, mt: gcs.MsgType, d: dict[str, Any]) -> None:
        i = lk.index
        name = mt.name
        self.received += 1
        clock = self.clock
        if name == "SYSTEM_TIME":
            clock.system_time(i, d["time_unix_usec"], d["time_boot_ms"])
        t_ns = clock.stamp(i, d.get("time_boot_ms"))
        self.log.mavlink_fast(i, mt, d, t_ns)
        if name == "HEARTBEAT" and d["type"] == gcs.mavlink.MAV_TYPE_GCS:
            return  # another ground station on the link
        for handler in self._table.get(name, ()):
            handler(i, d, t_ns)

    def publish(self, i: int, name: str, d: dict[str, Any], t_ns: int) -> None:
        """A message the executor made (logged by its own handlers): to the handlers of ``name``."""
        for handler in self._table.get(name, ()):
            handler(i, d, t_ns)
