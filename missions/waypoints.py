"""A UAV's mission as a QGC WPL 110 waypoint file, the text format of MAVProxy's ``wp load`` and
Mission Planner.

The format (pymavlink's ``mavwp.MAVWPLoader``, which MAVProxy loads with): a first line
``QGC WPL 110``, then one line per mission item, 12 tab-separated fields::

    seq  current  frame  command  param1  param2  param3  param4  x  y  z  autocontinue

``x`` / ``y`` are latitude / longitude in degrees for an item with a position, else the integers the
item carries; ``z`` is metres (relative to home in frame 3).  A ground station sends the lines as
they are, seq 0 included, so the file holds exactly the dialect's items: on ArduPilot seq 0 is the
home slot (the autopilot replaces it with its home), on PX4 seq 0 is the first real item.

Frames are the ones ground stations write in this format (as in :mod:`missions.qgc`): the ``_INT``
frames of MISSION_ITEM_INT become their float twins (6 -> 3, 5 -> 0, 11 -> 10), which both autopilots
read with the same meaning; MAV_FRAME_MISSION (2) stays 2.

Latitudes and longitudes are the item's degE7 integers with a quarter of the last unit added away
from zero (at most 2.5e-9 degrees, under 0.3 mm): a reader that truncates ``deg * 1e7`` to an
integer (MAVProxy) and one that rounds it both get the item's exact integer, which a plain seven-decimal
text would miss for about one value in sixteen.  Parameters and altitudes are the float32 values sent,
written so that they read back bit for bit (NaN as ``nan``).
"""

from __future__ import annotations

import math

from uav_twin.missions.items import MAV_FRAME_MISSION, MissionItem
from uav_twin.missions.qgc import STORED_FRAME

HEADER = "QGC WPL 110"


def _degrees(e7: int) -> str:
    """A degE7 integer as degrees that truncating and rounding readers both turn back into ``e7``."""
    return f"{(int(e7) + math.copysign(0.25, e7)) / 1e7:.9f}"


def _number(v: float) -> str:
    """A float32 value as the shortest text that reads back to it (``nan`` for NaN)."""
    return repr(float(v))


def waypoint_line(item: MissionItem) -> str:
    """The file's line for ``item`` (12 tab-separated fields, no newline)."""
    if item.frame == MAV_FRAME_MISSION:  # no position: x, y are the integers the item carries
        x, y = str(int(item.x)), str(int(item.y))
    else:
        x, y = _degrees(item.x), _degrees(item.y)
    fields = [
        str(item.seq),
        str(int(item.current)),
        str(STORED_FRAME.get(item.frame, item.frame)),
        str(int(item.command)),
        *(_number(p) for p in item.params()),
        x,
        y,
        _number(item.z),
        str(int(item.autocontinue)),
    ]
    return "\t".join(fields)


def waypoints_text(items: list[MissionItem]) -> str:
    """The whole QGC WPL 110 file of a mission (the header alone for an empty one)."""
    return "\n".join([HEADER, *(waypoint_line(it) for it in items)]) + "\n"
