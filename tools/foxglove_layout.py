"""The Foxglove layout of a run's log (:func:`layout_for_log`, ``uav-twin layout``): map, 3D scene,
battery / altitude / harvest plots and the events for the log's whole fleet, naming only the topics the
log holds, built with the foxglove SDK's layout classes.  ``uav-twin run`` writes one beside its log.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from uav_twin.missions.summary import SHADOW_TOPIC
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.io import atomic_write_text


def _nvf(i: int, name: str) -> str:
    """The message path of UAV ``i``'s NAMED_VALUE_FLOAT ``name``."""
    return f'/uav{i}/mavlink/NAMED_VALUE_FLOAT{{name=="{name}"}}.value'


def _plot(fl: Any, title: str, paths: list[tuple[str, str]], ylabel: str) -> Any:
    """A plot panel of the (message path, label) series ``paths``."""
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=v, label=lab, enabled=True, timestamp_method="receiveTime")
                for v, lab in paths
            ],
            show_legend=True,
            legend_display="left",
            y_axis_label=ylabel,
        ),
    )


def _plots(fl: Any, uavs: range) -> list[Any]:
    """The battery (the plan's model, Wh), reported battery (%), energy used (measured and modelled, Wh),
    altitude (mm), harvest (W) and serving plots."""
    battery = _plot(
        fl,
        "Battery, the plan's model (twin BATT_WH; energy shadow on a real autopilot)",
        [(_nvf(i, "BATT_WH"), f"uav{i}") for i in uavs]
        + [(f"/uav{i}/{SHADOW_TOPIC}.battery_wh", f"uav{i} shadow") for i in uavs]
        + [(f"/plan/battery.battery_wh[{i}]", f"uav{i} plan") for i in uavs],
        "Wh",
    )
    reported = _plot(
        fl,
        "Battery the vehicle reports (BATTERY_STATUS)",
        [(f"/uav{i}/mavlink/BATTERY_STATUS.battery_remaining", f"uav{i}") for i in uavs],
        "%",
    )
    altitude = _plot(
        fl,
        "Altitude above home",
        [(f"/uav{i}/mavlink/GLOBAL_POSITION_INT.relative_alt", f"uav{i}") for i in uavs],
        "mm",
    )
    harvest = _plot(fl, "Harvest power (P_HARV)", [(_nvf(i, "P_HARV"), f"uav{i}") for i in uavs], "W")
    serving = _plot(
        fl,
        "UAVs serving against the plan and the service floor",
        [
            ("/fleet/serving.serving", "serving"),
            ("/fleet/serving.planned", "planned"),
            ("/fleet/serving.min_serving", "floor (p_min)"),
        ],
        "UAVs",
    )
    energy = _plot(
        fl,
        "Energy used in the window: the vehicle's own measurement against the model's",
        [(f"/uav{i}/{SHADOW_TOPIC}.vehicle_wh", f"uav{i} measured") for i in uavs]
        + [(f"/uav{i}/{SHADOW_TOPIC}.model_wh", f"uav{i} model") for i in uavs],
        "Wh",
    )
    return [battery, reported, energy, altitude, harvest, serving]


def _views(fl: Any, uavs: range, has: Any) -> tuple[Any, Any]:
    """The map (each UAV's last hour of positions) and the 3D scene (site ENU frame); None for a
    view whose topics ``has`` does not hold."""
    topics = {"/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True)}
    three = fl.ThreeDeePanel(
        title="Fleet (site ENU frame)",
        config=fl.ThreeDeeConfig(topics=topics, follow_tf="site", fixed_frame="site"),
    )
    mapp = fl.MapPanel(
        title="Map",
        config=fl.MapConfig(
            layer="map",
            zoom_level=14,
            topic_config={
                f"/uav{i}/location": fl.MapTopicSettings(
                    history_mode="last-n-seconds", time_window_seconds=3600
                )
                for i in uavs
                if has(f"/uav{i}/location")
            },
        ),
    )
    if not has("/scene"):
        three = None
    return (mapp if mapp.config.topic_config else None), three


def _column(fl: Any, panels: list[tuple[float, Any]]) -> Any:
    """A column of (proportion, panel) rows."""
    return fl.SplitContainer(
        direction="column",
        items=[fl.SplitItem(proportion=p, content=c) for p, c in panels],
    )


def foxglove_layout(n_uavs: int, topics: set[str] | None = None) -> str:
    """A Foxglove layout (JSON) for a log of ``n_uavs`` UAVs: map, 3D scene, battery / altitude /
    harvest plots, events; with ``topics``, only the series and panels whose topic the log holds."""
    from foxglove import layouts as fl

    def has(path: str) -> bool:
        return topics is None or _topic(path) in topics

    uavs = range(n_uavs)
    plots = [_keep(fl, p, has) for p in _plots(fl, uavs)]
    mapp, three = _views(fl, uavs, has)
    events = fl.LogPanel(title="Events") if has("/events") else None
    left = _column(fl, [(1, p) for p in (mapp, three) if p is not None])
    weights = (1, 0.7, 0.8, 1, 1, 0.8)
    right = _column(
        fl,
        [(w, p) for w, p in zip(weights, plots, strict=True) if p is not None]
        + ([(0.6, events)] if events is not None else []),
    )
    layout = fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[fl.SplitItem(proportion=1, content=left), fl.SplitItem(proportion=1, content=right)],
        )
    )
    return layout.to_json()


def _topic(path: str) -> str:
    """The topic of a message path (``/uav0/mavlink/X{...}.value`` -> ``/uav0/mavlink/X``)."""
    return re.split(r"[{.]", path, maxsplit=1)[0]


def _keep(fl: Any, panel: Any, has: Any) -> Any:
    """``panel`` with only the series whose topic ``has`` holds; None when none is left."""
    paths = [s for s in panel.config.paths if has(s.value)]
    if not paths:
        return None
    panel.config.paths = paths
    return panel


def log_fleet(path: str | Path) -> tuple[int, set[str]]:
    """(the fleet's size, every topic) of a uav-twin MCAP log; one line when it is not one."""
    from uav_twin.tools.foxglove_serve import log_channels

    p = Path(path)
    if not p.is_file():
        raise UavTwinError(f"{p}: no such file (give a uav-twin run's MCAP log)")
    with open(p, "rb") as fh:
        if fh.read(8) != b"\x89MCAP0\r\n":
            raise UavTwinError(f"{p}: not an MCAP file (give a uav-twin run's .mcap log)")
    topics = {ch[0] for ch in log_channels(p).values()}
    ids = [int(m.group(1)) for t in topics if (m := re.match(r"/uav(\d+)/", t))]
    if not ids:
        raise UavTwinError(f"{p}: no UAV topics (/uav<i>/...): not a uav-twin run's log")
    return max(ids) + 1, topics


def layout_for_log(path: str | Path) -> str:
    """The Foxglove layout (JSON) of a log: its whole fleet, only the topics it holds."""
    n, topics = log_fleet(path)
    return foxglove_layout(n, topics)


def write_log_layout(log: str | Path, out: str | Path) -> Path:
    """Write the layout of ``log`` to ``out`` (atomically); returns ``out``."""
    text = json.dumps(json.loads(layout_for_log(log)), indent=1) + "\n"
    atomic_write_text(out, text)
    return Path(out)
