"""``uav-twin replay LOG.mcap``: the summary from the log alone, plots, and Foxglove streaming.

The plan is read from the log's ``plan.json`` attachment (or its ``plan`` metadata); the
telemetry from its ``/uav<i>/mavlink/*`` channels is fed, in file order, to the same
:class:`missions.summary.DaySummary` the live run used, so the two summaries are equal.  A
truncated log (a killed run) replays up to its last whole chunk, with a warning.
"""

from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uav_twin.missions.items import item_from_dict
from uav_twin.missions.mcaplog import LogReader
from uav_twin.missions.plan import Plan, plan_from_dict
from uav_twin.missions.summary import SHADOW_TOPIC, SUMMARY_INPUTS, DaySummary
from uav_twin.missions.summary import format_summary as _format_day
from uav_twin.twin.model.errors import PlanError, UavTwinError
from uav_twin.twin.model.evaluate import min_serving
from uav_twin.twin.model.io import atomic_write_bytes, atomic_write_text

_TOPIC = re.compile(r"/uav(\d+)/mavlink/([A-Z0-9_]+)$")
_SHADOW = re.compile(r"/uav(\d+)/" + re.escape(SHADOW_TOPIC) + "$")


@dataclass
class Replay:
    summary: dict[str, Any]
    plan: Plan
    day: DaySummary
    live_summary: dict[str, Any] | None
    truncated: str | None
    messages: int
    topics: dict[str, int] = field(default_factory=dict)
    events: list[tuple[int, int, str]] = field(default_factory=list)  # (t_ns, level, text)
    deviation_check: DeviationCheck | None = None  # None: the log's summary holds no deviation block


# tolerances of the deviation check: the logged records are rounded (state 3, capacity and objective
# 4 decimals), so a re-derived forecast differs by far less than these; the state against the log's
# battery at the hour boundary: the executor's own 0.5 Wh tolerance (see BATT_WH_TOL below)
OBJECTIVE_TOL = 1e-2
BATTERY_END_TOL_WH = 1e-2
BATT_WH_TOL = 0.5
_VIOLATIONS = ("c31_violations", "c32_violations", "empty_battery", "grounded")


@dataclass
class DeviationCheck:
    """The live executor's deviation block re-derived from the log: every forecast record's forecast
    (and re-plan forecast, where the re-plan was adopted) re-run from the record's own inputs, and the
    state of each boundary-triggered record against the battery the log holds at that hour."""

    forecasts: int = 0  # forecast records re-derived
    replan_forecasts: int = 0  # their adopted re-plans' forecasts re-derived
    states: int = 0  # (record, uav) boundary battery values compared with the log
    mismatches: list[str] = field(default_factory=list)  # one line each

    @property
    def ok(self) -> bool:
        return not self.mismatches

    def to_dict(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "forecasts_checked": self.forecasts,
            "replan_forecasts_checked": self.replan_forecasts,
            "states_checked": self.states,
            "mismatches": list(self.mismatches),
        }

    def line(self) -> str:
        head = (
            f"deviation check: {self.forecasts} forecast(s) and {self.replan_forecasts} re-plan forecast(s)"
            f" re-derived, {self.states} boundary battery value(s) against the log"
        )
        if self.ok:
            return head + ": ok"
        return "\n".join(
            [f"{head}: {len(self.mismatches)} MISMATCH(ES)"] + [f"  {m}" for m in self.mismatches]
        )


def _plan_of(reader: LogReader, path: Path) -> Plan:
    raw = reader.attachments.get("plan.json")
    if raw is None and "plan" in reader.metadata:
        raw = reader.metadata["plan"].get("json", "").encode()
    if raw is None:
        raise UavTwinError(f"{path}: no plan in this log (not written by 'uav-twin run'?)")
    try:
        return plan_from_dict(json.loads(raw), source=f"{path}: plan")
    except (json.JSONDecodeError, PlanError) as err:
        raise UavTwinError(f"{path}: the plan stored in the log is unreadable ({err})") from None


def _day_of(reader: LogReader, path: Path) -> DaySummary:
    """The summary the live run kept: its plan, the missions it flew (each vehicle's dialect) and its
    window, from the log's header."""
    plan = _plan_of(reader, path)
    run = reader.metadata.get("run", {})
    try:
        missions = [[item_from_dict(d) for d in m] for m in json.loads(run["missions"])]
        end_s = json.loads(run["window"])["end_s"] if "window" in run else None
    except (KeyError, TypeError, ValueError):
        return DaySummary(plan)  # a log from before the run began (cut short), or without missions
    return DaySummary(plan, missions, end_s=end_s)


def replay_log(path: str | Path) -> Replay:
    """Read ``path`` once and recompute the day's summary."""
    p = Path(path)
    if not p.is_file():
        raise UavTwinError(f"{p}: log file not found (make one with 'uav-twin run --out FILE')")
    with open(p, "rb") as fh:
        magic = fh.read(8)
    if magic != b"\x89MCAP0\r\n":
        raise UavTwinError(f"{p}: not an MCAP file")
    reader = LogReader(p)
    day: DaySummary | None = None
    feed_ids: dict[int, tuple[int, str] | None] = {}
    topics: dict[str, int] = {}
    events: list[tuple[int, int, str]] = []
    inputs = set(SUMMARY_INPUTS)
    loads = json.loads
    for cid, t_ns, data in reader.records():
        route = feed_ids.get(cid, ...)
        if route is ...:
            topic = reader.channels[cid][0]
            m = _TOPIC.match(topic)
            route = (int(m.group(1)), m.group(2)) if m and m.group(2) in inputs else None
            if (s := _SHADOW.match(topic)) is not None:
                route = (int(s.group(1)), "TWIN_BATTERY")
            if topic == "/events":
                route = (-1, "/events")
            feed_ids[cid] = route
        topic = reader.channels[cid][0]
        topics[topic] = topics.get(topic, 0) + 1
        if route is None:
            continue
        if route[0] < 0:
            d = loads(data)
            events.append((t_ns, d.get("level", 0), d.get("message", "")))
            continue
        if day is None:
            if "run" not in reader.metadata:
                continue  # the bring-up: the day's summary begins with its missions
            day = _day_of(reader, p)
        day.feed(route[0], t_ns, route[1], loads(data))
    if day is None:
        day = _day_of(reader, p)
    summary = day.result()
    summary["log"] = p.name
    live = None
    if "summary" in reader.metadata:
        try:
            live = json.loads(reader.metadata["summary"]["json"])
        except (KeyError, json.JSONDecodeError):
            live = None
    dev_check = None
    if isinstance(live, dict) and live.get("deviation"):
        dev_check = check_deviation(day.plan, day, live["deviation"])
        summary["deviation_check"] = dev_check.to_dict()
    return Replay(
        summary=summary,
        plan=day.plan,
        day=day,
        live_summary=live,
        truncated=reader.truncated if not reader.complete else None,
        messages=reader.messages,
        topics=topics,
        events=events,
        deviation_check=dev_check,
    )


def comparable(summary: dict[str, Any]) -> dict[str, Any]:
    """The part of a summary that a replay must reproduce.

    Everything but ``run`` (how the run went: retries, silences, timings), ``deviation`` (the live
    executor's forecasts and re-planning decisions: not part of the replayed summary, but re-derived
    from the log by :func:`check_deviation`) and ``deviation_check`` (that check's result).
    """
    return {k: v for k, v in summary.items() if k not in ("run", "deviation", "deviation_check")}


def format_summary(summary: dict[str, Any]) -> str:
    """The executor's table, plus the deviation check's line(s) where the summary holds one."""
    text = _format_day(summary)
    dc = summary.get("deviation_check")
    if dc:
        chk = DeviationCheck(
            dc["forecasts_checked"], dc["replan_forecasts_checked"], dc["states_checked"], dc["mismatches"]
        )
        text += "\n" + chk.line()
    return text


def _compare_forecast(where: str, logged: Any, fc: Any, out: list[str]) -> None:
    """Does the re-derived :class:`twin.model.forecast.Forecast` ``fc`` reproduce ``logged`` (its to_dict)?"""
    if not isinstance(logged, dict):
        out.append(f"{where}: no forecast logged")
        return
    got = fc.to_dict()
    if got["start_hour"] != logged.get("start_hour"):
        out.append(f"{where}: start hour {logged.get('start_hour')} logged, {got['start_hour']} re-derived")
    obj = logged.get("objective")
    if not isinstance(obj, (int, float)) or abs(obj - got["objective"]) > OBJECTIVE_TOL:
        out.append(f"{where}: objective {obj} logged, {got['objective']:.4f} re-derived")
    want = logged.get("battery_end_wh")
    if not isinstance(want, list) or len(want) != len(got["battery_end_wh"]):
        out.append(f"{where}: battery_end_wh {want} logged, {got['battery_end_wh']} re-derived")
    else:
        bad = [
            f"uav{i} {w} vs {g:.3f} Wh"
            for i, (w, g) in enumerate(zip(want, got["battery_end_wh"], strict=True))
            if not isinstance(w, (int, float)) or abs(w - g) > BATTERY_END_TOL_WH
        ]
        if bad:
            out.append(f"{where}: battery at the day's end logged vs re-derived: {', '.join(bad)}")
    for key in _VIOLATIONS:
        if logged.get(key, []) != got[key]:
            out.append(f"{where}: {key} {logged.get(key)} logged, {got[key]} re-derived")


def check_deviation(plan: Plan, day: DaySummary, deviation: dict[str, Any]) -> DeviationCheck:
    """Re-derive the live executor's ``deviation`` block (``summary["deviation"]``) from the log.

    Each forecast record is re-run with :func:`twin.model.forecast.forecast` from its own inputs: the
    plan's scenario and P2 tables; the schedule then in force (the plan's, with the schedule of each
    re-plan adopted by an earlier record from its ``from_hour`` on); ``state_at_hour``, ``state_wh``,
    ``capacity_wh``, ``failed``; and the levels the executor used, which it does not record: for a
    boundary check (``underway``) the level of each UAV's altitude at that hour in the log
    (:meth:`DaySummary.levels_at`), for a fault the schedule's level of the hour before.  An
    adopted re-plan's ``replan_forecast`` is re-run the same way under its new schedule.  The state of
    a boundary-triggered record must be the BATT_WH the log holds at that hour (within
    ``BATT_WH_TOL``), where the log holds one.
    """
    from uav_twin.twin.model.forecast import forecast

    chk = DeviationCheck()
    out = chk.mismatches
    s = plan.scenario
    served, total = np.asarray(plan.served_users), np.asarray(plan.total_users)
    T, N = plan.n_hours, plan.n_uavs
    sched = plan.schedule_array().astype(np.int64)
    replans = list(deviation.get("replans") or [])
    adopted = 0
    for k, rec in enumerate(deviation.get("forecasts") or []):
        where = f"forecast {k} (at {rec.get('at_h')} h)"
        try:
            b = int(rec["state_at_hour"])
            e = np.asarray(rec["state_wh"], dtype=float)
            cap = np.asarray(rec["capacity_wh"], dtype=float)
            failed = np.asarray(rec["failed"], dtype=bool)
        except (KeyError, TypeError, ValueError) as err:
            out.append(f"{where}: unreadable record ({err!r})")
            continue
        if not 1 <= b < T or not (e.shape == cap.shape == failed.shape == (N,)):
            out.append(
                f"{where}: state at hour {b} for {e.shape} UAVs does not fit the plan ({T} h, {N} UAVs)"
            )
            continue
        if rec.get("underway"):  # an hour-boundary check: levels and state measured at hour b
            lv = day.levels_at(b, sched[b - 1])
            for i in range(N):
                meas = day.batt[i].at_b[b]
                if not math.isfinite(meas):
                    continue  # no BATT_WH at that hour in the log: the executor used its prediction
                chk.states += 1
                if abs(meas - e[i]) > BATT_WH_TOL:
                    out.append(
                        f"{where}: uav{i} state {e[i]:.3f} Wh logged, the log's battery at {b:02d}:00 is "
                        f"{meas:.3f} Wh"
                    )
        else:
            lv = sched[b - 1].copy()
        fc = forecast(s, sched[b:], served, total, b, e, lv, cap, failed)
        chk.forecasts += 1
        _compare_forecast(where, rec.get("forecast"), fc, out)
        if rec.get("replanned"):
            if adopted >= len(replans):
                out.append(f"{where}: re-planned, but no re-plan {adopted} in the block")
                continue
            rp = replans[adopted]
            adopted += 1
            try:
                r = int(rp["from_hour"])
                new = sched.copy()
                new[r:] = np.asarray(rp["schedule"], dtype=np.int64)
            except (KeyError, TypeError, ValueError) as err:
                out.append(f"{where}: unreadable re-plan {adopted - 1} ({err!r})")
                continue
            fc_new = forecast(s, new[b:], served, total, b, e, lv, cap, failed)
            chk.replan_forecasts += 1
            _compare_forecast(f"{where}, re-plan from hour {r}", rec.get("replan_forecast"), fc_new, out)
            _compare_forecast(f"re-plan {adopted - 1} (from hour {r})", rp.get("forecast"), fc_new, out)
            sched = new
    if adopted != len(replans):
        out.append(f"{len(replans)} re-plan(s) in the block, {adopted} adopted by its forecast records")
    return chk


# --------------------------------------------------------------------------- plots
def write_plots(rep: Replay, out_dir: str | Path) -> list[Path]:
    """battery.png, levels.png, serving.png, harvest.png in ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plan, day, s = rep.plan, rep.day, rep.plan.scenario
    T, N = plan.n_hours, plan.n_uavs
    files = []

    def save(fig, name):
        import io

        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        atomic_write_bytes(out / name, buf.getvalue())
        files.append(out / name)

    fig, ax = plt.subplots(figsize=(11, 5))
    pred = np.asarray(plan.predicted.get("battery_wh") or plan.evaluate().battery_end_wh)
    for i in range(N):
        ser = day._battery_series(i)
        (ln,) = ax.plot(np.asarray(ser.t) / 3600.0, ser.v, lw=1.0, label=f"uav{i}")
        ax.plot(np.arange(1, T + 1), pred[:, i], "o", ms=3, color=ln.get_color(), alpha=0.6)
    ax.set(
        xlabel="hour of day (UTC)",
        ylabel="battery, Wh",
        title="Battery per UAV (lines: measured; dots: plan)",
        xlim=(0, T),
        ylim=(0, s.battery.capacity_wh * 1.05),
    )
    ax.grid(alpha=0.3)
    if N <= 20:
        ax.legend(ncol=min(N, 9), fontsize=7, loc="lower left")
    save(fig, "battery.png")

    fig, ax = plt.subplots(figsize=(11, 5))
    for i in range(N):
        ser = day.alt[i]
        ax.plot(np.asarray(ser.t) / 3600.0, np.asarray(ser.v) + i * 8.0, lw=1.0, label=f"uav{i}")
    for h in s.heights:
        ax.axhline(h, color="k", lw=0.5, ls=":")
    ax.set(
        xlabel="hour of day (UTC)",
        ylabel="altitude above home, m (uav i offset by 8 i m)",
        title="Level of every UAV (ground / serve / charge)",
        xlim=(0, T),
    )
    ax.grid(alpha=0.3)
    save(fig, "levels.png")

    hours = rep.summary["hours"]
    fig, ax = plt.subplots(figsize=(11, 4))
    x = np.arange(T)
    ax.bar(x, [h["n_serving"] for h in hours], color="tab:blue", label="serving (measured, end of hour)")
    mins = min_serving(plan.served_users, plan.total_users, s.service.p_min)
    ax.step(
        np.append(x, T) - 0.5,
        np.append(mins, mins[-1]),
        where="post",
        color="tab:red",
        label=f"minimum for {s.service.p_min:.0%} service",
    )
    ax.plot(x, [h["n_serving_planned"] for h in hours], "k.", label="planned")
    ax.set(xlabel="hour", ylabel="UAVs", title="Serving UAVs per hour against the minimum")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    save(fig, "serving.png")

    fig, ax = plt.subplots(figsize=(11, 4))
    ax.bar(x - 0.2, [h["harvest_wh"] or 0.0 for h in hours], 0.4, label="harvest, measured")
    ax.bar(x + 0.2, [h["harvest_wh_predicted"] or 0.0 for h in hours], 0.4, label="harvest, plan")
    ax.plot(x, [h["consumption_wh"] or 0.0 for h in hours], "k.-", lw=0.8, label="consumption, measured")
    ax.set(xlabel="hour", ylabel="Wh (fleet)", title="Harvest and consumption per hour")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    save(fig, "harvest.png")
    return files


# --------------------------------------------------------------------------- Foxglove server
def serve(
    path: str | Path,
    speed: float = 60.0,
    host: str = "127.0.0.1",
    port: int = 8765,
    loop: bool = False,
    max_wall_s: float | None = None,
    linger: bool = False,
) -> int:
    """Stream the log through the foxglove SDK WebSocket server at ``speed`` simulated seconds per wall
    second; returns the messages sent.  ``loop``: start over at the end; ``linger``: keep the server up
    after the end (until Ctrl-C); ``max_wall_s``: stop after this long whatever happens."""
    import foxglove

    ctx = foxglove.Context()
    try:
        server = foxglove.start_server(name="uav-twin replay", host=host, port=port, context=ctx)
    except Exception as err:
        raise UavTwinError(f"--serve: cannot listen on {host}:{port} ({err})") from None
    chans: dict[tuple[str, str], Any] = {}
    sent = 0
    wall0 = time.monotonic()

    def out_of_time() -> bool:
        return max_wall_s is not None and time.monotonic() - wall0 > max_wall_s

    try:
        while True:
            reader = LogReader(path)  # streamed, not loaded: a day is millions of messages
            start_wall = start_t = None
            for cid, t_ns, data in reader.records():
                topic, sname, senc, sdata, menc = reader.channels[cid]
                ch = chans.get((topic, sname))
                if ch is None:
                    schema = foxglove.Schema(name=sname, encoding=senc, data=sdata) if sname else None
                    ch = foxglove.Channel(topic, schema=schema, message_encoding=menc, context=ctx)
                    chans[(topic, sname)] = ch
                if start_wall is None:
                    start_wall, start_t = time.monotonic(), t_ns
                due = start_wall + (t_ns - start_t) / 1e9 / speed
                while (wait := due - time.monotonic()) > 0:
                    time.sleep(min(wait, 0.25))
                    if out_of_time():
                        return sent
                ch.log(data, log_time=t_ns)
                sent += 1
                if sent & 1023 == 0 and out_of_time():
                    return sent
            if sent == 0:
                raise UavTwinError(f"{path}: no messages to stream")
            if not loop:
                break
        while linger and not out_of_time():
            time.sleep(0.25)
    finally:
        server.stop()
    return sent


def write_replay_outputs(rep: Replay, out_dir: str | Path) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    p = out / "summary.json"
    atomic_write_text(p, json.dumps(rep.summary, indent=1) + "\n")
    return p


__all__ = [
    "DeviationCheck",
    "Replay",
    "check_deviation",
    "comparable",
    "format_summary",
    "replay_log",
    "serve",
    "write_plots",
]


# --------------------------------------------------------------------------- Foxglove layout
def foxglove_layout(n_uavs: int = 17) -> str:
    """A Foxglove layout (JSON) for a run's log: map, 3D scene, battery / altitude / harvest plots, events."""
    from foxglove import layouts as fl

    def nvf(i: int, name: str) -> str:
        return f'/uav{i}/mavlink/NAMED_VALUE_FLOAT{{name=="{name}"}}.value'

    def plot(title: str, paths: list[tuple[str, str]], ylabel: str):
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

    uavs = range(n_uavs)
    battery = plot(
        "Battery, the plan's model (twin BATT_WH; energy shadow on a real autopilot)",
        [(nvf(i, "BATT_WH"), f"uav{i}") for i in uavs]
        + [(f"/uav{i}/{SHADOW_TOPIC}.battery_wh", f"uav{i} shadow") for i in uavs],
        "Wh",
    )
    reported = plot(
        "Battery the vehicle reports (BATTERY_STATUS)",
        [(f"/uav{i}/mavlink/BATTERY_STATUS.battery_remaining", f"uav{i}") for i in uavs],
        "%",
    )
    altitude = plot(
        "Altitude above home",
        [(f"/uav{i}/mavlink/GLOBAL_POSITION_INT.relative_alt", f"uav{i}") for i in uavs],
        "mm",
    )
    harvest = plot("Harvest power (P_HARV)", [(nvf(i, "P_HARV"), f"uav{i}") for i in uavs], "W")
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
    events = fl.LogPanel(title="Events")
    layout = fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(
                    proportion=1,
                    content=fl.SplitContainer(
                        direction="column",
                        items=[
                            fl.SplitItem(proportion=1, content=mapp),
                            fl.SplitItem(proportion=1, content=three),
                        ],
                    ),
                ),
                fl.SplitItem(
                    proportion=1,
                    content=fl.SplitContainer(
                        direction="column",
                        items=[
                            fl.SplitItem(proportion=1, content=battery),
                            fl.SplitItem(proportion=0.7, content=reported),
                            fl.SplitItem(proportion=1, content=altitude),
                            fl.SplitItem(proportion=1, content=harvest),
                            fl.SplitItem(proportion=0.6, content=events),
                        ],
                    ),
                ),
            ],
        )
    )
    return layout.to_json()


if __name__ == "__main__":  # python -m uav_twin.tools.replay  -> regenerate tools/foxglove_layout.json
    import sys as _sys

    n = int(_sys.argv[1]) if len(_sys.argv) > 1 else 17
    text = foxglove_layout(n)
    atomic_write_text(
        Path(__file__).with_name("foxglove_layout.json"), json.dumps(json.loads(text), indent=1) + "\n"
    )
    print(f"wrote tools/foxglove_layout.json for {n} UAVs")
