"""A UAV's mission as a QGroundControl plan file (``.plan``: JSON, ``fileType`` "Plan", version 1).

The layout is QGroundControl's own (``MissionController::save``, ``SimpleMissionItem::save``,
``MissionItem::save``; the "Plan File Format" page of its developer guide):

- ``mission``: version 2, ``firmwareType`` (MAV_AUTOPILOT), ``vehicleType`` (MAV_TYPE 2, quadrotor),
  ``cruiseSpeed`` / ``hoverSpeed`` (m/s), ``globalPlanAltitudeMode`` (1: relative to home),
  ``plannedHomePosition`` [lat deg, lon deg, alt m AMSL] and ``items``, one ``SimpleItem`` per mission
  item: ``type``, ``autoContinue``, ``command``, ``doJumpId`` (its 1-based place in the file, seq 0
  being the home), ``frame``, ``params`` [p1, p2, p3, p4, lat deg, lon deg, alt m] with NaN as null;
  an item with a position also carries ``AltitudeMode`` (1: relative), ``Altitude`` and
  ``AMSLAltAboveTerrain`` (null: not computed), as QGroundControl writes them.
- ``geoFence`` and ``rallyPoints``: empty, version 2.

The home is ``plannedHomePosition``, never an item: QGroundControl sends it as seq 0 to an autopilot
that keeps its home there (ArduPilot) and leaves it out for one that does not (PX4), so the dialect's
home placeholder (kind HOME) is dropped.  Frames are the ones QGroundControl stores: the ``_INT``
frames of MISSION_ITEM_INT become their float twins (6 -> 3, 5 -> 0, 11 -> 10); MAV_FRAME_MISSION
(2) stays 2.
"""

from __future__ import annotations

import math
from typing import Any

from uav_twin.missions.items import HOME, MAV_FRAME_MISSION, MissionItem, enu_to_latlon_e7, home_xy

FILE_TYPE, FILE_VERSION, MISSION_VERSION, FENCE_VERSION, RALLY_VERSION = "Plan", 1, 2, 2, 2
GROUND_STATION = "QGroundControl"
MAV_TYPE_QUADROTOR = 2
ALTITUDE_MODE_RELATIVE = 1  # QGroundControl's AltMode: AltitudeModeRelative (MAV_FRAME_GLOBAL_RELATIVE_ALT)
#: MISSION_ITEM_INT frame -> the frame QGroundControl stores for it
STORED_FRAME = {5: 0, 6: 3, 11: 10}


def _param(v: float) -> float | None:
    """A parameter as QGroundControl's JSON carries it: NaN is null."""
    return None if math.isnan(v) else float(v)


def simple_item(item: MissionItem, jump_id: int) -> dict[str, Any]:
    """The ``SimpleItem`` of ``item``, ``jump_id`` its 1-based place in the file."""
    has_position = item.frame != MAV_FRAME_MISSION
    lat, lon = (item.x / 1e7, item.y / 1e7) if has_position else (0.0, 0.0)
    out: dict[str, Any] = {}
    if has_position:
        out.update(AMSLAltAboveTerrain=None, Altitude=_param(item.z), AltitudeMode=ALTITUDE_MODE_RELATIVE)
    out.update(
        autoContinue=bool(item.autocontinue),
        command=int(item.command),
        doJumpId=jump_id,
        frame=STORED_FRAME.get(item.frame, item.frame),
        params=[*(_param(p) for p in item.params()), lat, lon, _param(item.z)],
        type="SimpleItem",
    )
    return out


def plan_document(plan: Any, uav: int, items: list[MissionItem], autopilot: int) -> dict[str, Any]:
    """The plan file of UAV ``uav`` flying ``items`` (its dialect's mission) on ``autopilot``
    (MAV_AUTOPILOT: 12 PX4, 3 ArduPilot)."""
    s = plan.scenario
    lat_e7, lon_e7 = enu_to_latlon_e7(*home_xy(s, uav), plan.origin)
    mission_items = [it for it in items if it.kind != HOME]
    return {
        "fileType": FILE_TYPE,
        "geoFence": {"circles": [], "polygons": [], "version": FENCE_VERSION},
        "groundStation": GROUND_STATION,
        "mission": {
            "cruiseSpeed": float(s.airframe.v_lv),
            "firmwareType": int(autopilot),
            "globalPlanAltitudeMode": ALTITUDE_MODE_RELATIVE,
            "hoverSpeed": float(s.airframe.v_lv),
            "items": [simple_item(it, k) for k, it in enumerate(mission_items, start=1)],
            "plannedHomePosition": [lat_e7 / 1e7, lon_e7 / 1e7, float(plan.origin[2])],
            "vehicleType": MAV_TYPE_QUADROTOR,
            "version": MISSION_VERSION,
        },
        "rallyPoints": {"points": [], "version": RALLY_VERSION},
        "version": FILE_VERSION,
    }
