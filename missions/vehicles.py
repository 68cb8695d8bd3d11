"""The vehicles a run flies, as the executor drives them: whatever started them.

Four kinds implement :class:`Vehicles`: the embedded twin in a child process
(:class:`missions.twinproc.FleetProcess`) or in several (:class:`missions.twinproc.FleetShards`) or in
a thread (:class:`missions.twinproc.InProcessFleet`), one SITL autopilot per UAV
(:class:`missions.sitl.SitlFleet`), and vehicles the run did not start (``--connect``, ``--attach``:
:class:`ConnectedVehicles`).  Only the embedded twin has a clock the run paces, can be muted at the end
of the day, unplugged (fault injection) and counted.
"""

from __future__ import annotations

from typing import Any, Protocol


class FleetClock(Protocol):
    """The embedded twin's clock, as the run paces it."""

    @property
    def is_max(self) -> bool:
        """Does it run as fast as it may (speed max: the run limits how far it runs ahead)?"""
        ...

    def set_limit(self, sim_t: float | None) -> None:
        """Never run past simulated ``sim_t`` (s since 00:00); None: no limit."""
        ...

    def resume(self) -> None:
        """Start the clock (it waits, paused, until every UAV has started)."""
        ...


class Vehicles(Protocol):
    """What the executor needs of its vehicles, whatever kind they are."""

    @property
    def clock(self) -> FleetClock | None:
        """The twin's clock the run paces and resumes; None: the vehicles keep their own time."""
        ...

    def dead(self) -> list[str]:
        """One line per vehicle whose process has ended (a SITL build that would not run)."""
        ...

    def set_muted(self, muted: bool) -> bool:
        """Stop (or go on) sending; False where the vehicles cannot be muted."""
        ...

    def unplug(self, i: int, wall_s: float) -> bool:
        """Vehicle ``i``'s link silent both ways for ``wall_s`` wall s; False where it cannot be."""
        ...

    def sync(self) -> None:
        """Return once every command sent so far has been applied (a round trip to a child process)."""
        ...

    def stats(self) -> dict[str, Any] | None:
        """The twin's counters (frames sent, worst heartbeat gap, link losses); None: not counted."""
        ...

    def record(self, received: int) -> dict[str, Any]:
        """What the summary's run block says of the vehicles (``received``: MAVLink messages received)."""
        ...

    def stop(self) -> None:
        """Stop what the run started (nothing for vehicles it did not start)."""
        ...


class OwnTime:
    """What vehicles that keep their own time do of :class:`Vehicles`: nothing to pace, mute, unplug
    or count (real autopilots, vehicles the run did not start)."""

    clock: FleetClock | None = None

    def set_muted(self, muted: bool) -> bool:
        return False

    def unplug(self, i: int, wall_s: float) -> bool:
        return False

    def sync(self) -> None:
        return None

    def stats(self) -> dict[str, Any] | None:
        return None


class ConnectedVehicles(OwnTime):
    """Vehicles the run did not start (``--connect``, ``--attach``): nothing to stop either."""

    def dead(self) -> list[str]:
        return []

    def record(self, received: int) -> dict[str, Any]:
        return {}

    def stop(self) -> None:
        return None


def twin_record(stats: dict[str, Any] | None, received: int) -> dict[str, Any]:
    """The embedded twin's counters for the summary's run block: frames it sent, its worst heartbeat
    gap, the frames it put on the wire that were never received (link faults drop before the wire)."""
    if stats is None:
        return {}
    return {
        "twin_frames_sent": int(stats["frames_sent"]),
        "twin_heartbeat_max_gap_s": round(stats["heartbeat_max_gap_s"], 3),
        "mavlink_lost": int(stats["frames_sent"]) - received,
        "link_lost": {
            k: int(stats.get(k, 0)) for k in ("tx_lost", "rx_lost", "tx_unplugged", "rx_unplugged")
        },
    }
