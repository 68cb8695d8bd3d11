"""The Foxglove layout of a run's log (:func:`foxglove_layout`): map, 3D scene, battery / altitude /
harvest plots and the events, built with the foxglove SDK's layout classes.

``python -m uav_twin.tools.foxglove_layout [N]`` (or ``python -m uav_twin.tools.replay [N]``) writes
it for N UAVs (default 17) to ``tools/foxglove_layout.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from uav_twin.missions.summary import SHADOW_TOPIC
from uav_twin.twin.model.io import atomic_write_text

LAYOUT_FILE = Path(__file__).with_name("foxglove_layout.json")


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
    """The battery (the plan's model, Wh), reported battery (%), altitude (mm) and harvest (W) plots."""
    battery = _plot(
        fl,
        "Battery, the plan's model (twin BATT_WH; energy shadow on a real autopilot)",
        [(_nvf(i, "BATT_WH"), f"uav{i}") for i in uavs]
        + [(f"/uav{i}/{SHADOW_TOPIC}.battery_wh", f"uav{i} shadow") for i in uavs],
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
    return [battery, reported, altitude, harvest]


def _views(fl: Any, uavs: range) -> tuple[Any, Any]:
    """The map (each UAV's last hour of positions) and the 3D scene (site ENU frame)."""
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
            },
        ),
    )
    return mapp, three


def _column(fl: Any, panels: list[tuple[float, Any]]) -> Any:
    """A column of (proportion, panel) rows."""
    return fl.SplitContainer(
        direction="column",
        items=[fl.SplitItem(proportion=p, content=c) for p, c in panels],
    )


def foxglove_layout(n_uavs: int = 17) -> str:
    """A Foxglove layout (JSON) for a run's log: map, 3D scene, battery / altitude / harvest plots, events."""
    from foxglove import layouts as fl

    uavs = range(n_uavs)
    battery, reported, altitude, harvest = _plots(fl, uavs)
    mapp, three = _views(fl, uavs)
    events = fl.LogPanel(title="Events")
    left = _column(fl, [(1, mapp), (1, three)])
    right = _column(fl, [(1, battery), (0.7, reported), (1, altitude), (1, harvest), (0.6, events)])
    layout = fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[fl.SplitItem(proportion=1, content=left), fl.SplitItem(proportion=1, content=right)],
        )
    )
    return layout.to_json()


def write_layout(argv: list[str]) -> None:
    """Write :data:`LAYOUT_FILE` for ``argv[0]`` UAVs (default 17)."""
    n = int(argv[0]) if argv else 17
    text = foxglove_layout(n)
    atomic_write_text(LAYOUT_FILE, json.dumps(json.loads(text), indent=1) + "\n")
    print(f"wrote tools/foxglove_layout.json for {n} UAVs")


if __name__ == "__main__":
    write_layout(sys.argv[1:])
