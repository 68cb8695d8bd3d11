"""What one sweep cell runs, in whatever process Ray gives it: plan, size, train (+ plan) or run (a
planned day flown in the twin).  :func:`run_cell` never raises: a failing cell returns its row with
``status = "failed"`` and a one-line ``error``, so the rest of the sweep goes on."""

from __future__ import annotations

import platform
import time
import traceback
from pathlib import Path
from typing import Any

#: sweep cells flying the twin draw their UDP ports here (the tests draw from 20000-49999)
CELL_PORTS = (50000, 59999)


def run_cell(task: dict[str, Any]) -> dict[str, Any]:
    """Run one cell.  ``task``: kind, base (scenario dict), mapping, options, sites, params, id, out
    (the sweep's folder).  Returns its result row: the params, the figures, ``status``, ``error``,
    ``wall_s`` and the ``node`` (host and Ray node) it ran on."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"cell": task["id"], **task["params"], "node": _node()}
    try:
        row.update(KIND_RUNNERS[task["kind"]](task))
        row["status"], row["error"] = "ok", ""
    except Exception as err:
        row["status"], row["error"] = "failed", _one_line(err)
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    return row


def _one_line(err: BaseException) -> str:
    from uav_twin.twin.model.errors import UavTwinError

    if isinstance(err, UavTwinError):
        return str(err)
    where = traceback.extract_tb(err.__traceback__)[-1] if err.__traceback__ else None
    at = f" ({Path(where.filename).name}:{where.lineno})" if where else ""
    return f"{type(err).__name__}: {err}{at}".replace("\n", " ")


def _node() -> str:
    try:
        import ray

        if ray.is_initialized():
            return f"{platform.node()}/{ray.get_runtime_context().get_node_id()[:8]}"
    except Exception:
        pass
    return platform.node()


def cell_scenario(task: dict[str, Any]):
    """The base scenario with the cell's grid values applied (a bad value raises one line)."""
    from uav_twin.twin.model.scenario import Scenario

    base = Scenario.from_dict(task["base"])
    changes: dict[str, Any] = {}
    for key, value in task["params"].items():
        if key == "uavs":
            changes["fleet.n_uavs"] = value
        elif key == "month":
            changes["site.date"] = _month_date(base.site.date, value)
        elif key == "date":
            changes["site.date"] = value
        elif key == "site":
            for k, v in task["sites"][value].items():
                changes[k if "." in k else f"site.{k}"] = v
        elif "." in key:
            changes[key] = value
    return base.override(**changes) if changes else base


def _month_date(base_date: str, month: Any) -> str:
    from uav_twin.twin.model.errors import UavTwinError

    if isinstance(month, bool) or not isinstance(month, int) or not 1 <= month <= 12:
        raise UavTwinError(f"month: expected 1..12, got {month!r}")
    return f"{base_date[:4]}-{month:02d}-15"


def cell_mapping(task: dict[str, Any], scenario):
    """The P2 mapping the cell plans on: the shipped one, its own (``p2``), or a file."""
    from uav_twin.policies.planners import default_mapping
    from uav_twin.twin.model.mapping import load_mapping

    src = task["mapping"]
    if src == "default":
        return default_mapping(scenario.fleet.n_uavs)[0]
    if src == "p2":
        from uav_twin.policies.p2.mapping import compute_mapping

        return compute_mapping(scenario)
    return load_mapping(src)


def _planner(task: dict[str, Any]) -> str:
    from uav_twin.twin.model.errors import UavTwinError

    name = task["params"].get("planner", "exact")
    if name not in ("exact", "greedy", "rollout", "ddpg"):
        raise UavTwinError(f"planner: expected exact, greedy, rollout or ddpg, got {name!r}")
    return name


def cell_inputs(task: dict[str, Any]):
    """(scenario, mapping) of the cell: its grid values applied, and the mapping it plans on."""
    scenario = cell_scenario(task)
    return scenario, cell_mapping(task, scenario)


def _plan(task: dict[str, Any], planner: str, scenario, mapping, *, model: str | None = None, problem=None):
    """(schedule, info) of the cell's day on ``scenario`` and ``mapping`` (``problem``: built already)."""
    from uav_twin.policies.planners import make_schedule

    opts = task["options"]
    kw: dict[str, Any] = {}
    if planner == "exact":
        kw = {"time_limit": float(opts["time_limit"]), "bin_wh": float(opts["bin_wh"]), "threads": 1}
        kw["concurrent_bound"] = False  # the bound not on a second core: a cell has the one CPU it declares
    elif planner == "ddpg" and model:
        kw = {"model": model}
    periodic = bool(task["params"].get("periodic", opts.get("periodic", False)))
    return make_schedule(planner, scenario, mapping, problem=problem, periodic=periodic, **kw)


def _plan_figures(info: dict[str, Any]) -> dict[str, Any]:
    keys = ("objective", "served_users", "harvest_wh", "consumption_wh", "feasible", "gap", "bound")
    out = {k: info.get(k) for k in keys}
    out["violations"] = int(info.get("c31_violations", 0) + info.get("c32_violations", 0))
    out["plan_s"] = round(float(info.get("plan_time_s", 0.0)), 3)
    if "steady_state" in info:
        out["steady_state"] = bool(info["steady_state"])
    return out


def plan_cell(task: dict[str, Any]) -> dict[str, Any]:
    """Plan the day with the cell's planner: the objective and what the evaluator says of it."""
    scenario, mapping = cell_inputs(task)
    _sched, info = _plan(task, _planner(task), scenario, mapping)
    return {"n_uavs": scenario.fleet.n_uavs, **_plan_figures(info)}


def size_cell(task: dict[str, Any]) -> dict[str, Any]:
    """The smallest fleet for one day from full batteries and for good (steady state)."""
    from uav_twin.policies.sizing import size_fleet
    from uav_twin.twin.model import physics

    scenario, mapping = cell_inputs(task)
    res = size_fleet(scenario, mapping, max_uavs=int(task["options"]["max_uavs"]))
    best = {r.n_uavs: r.objective for r in res.rows if r.periodic and r.feasible}
    tab = physics.transition_table(scenario)
    harvest = float(tab.harvest_wh[:, physics.CHARGE, physics.CHARGE].sum())
    return {
        "one_day": res.one_day,
        "perpetual": res.perpetual,
        "objective": best.get(res.perpetual) if res.perpetual is not None else None,
        "sizes_tried": len(res.rows),
        "harvest_wh_per_uav": round(harvest, 2),
    }


def train_cell(task: dict[str, Any]) -> dict[str, Any]:
    """Train one learner (the cell's seed) and plan the day with it; the model lands under
    ``out/models/<cell>``."""
    from uav_twin.policies.actor.learners import PRESETS
    from uav_twin.policies.actor.run import TrainRun
    from uav_twin.policies.actor.train import train_actor
    from uav_twin.policies.common.problem import make_problem
    from uav_twin.twin.model.errors import UavTwinError

    opts = task["options"]
    if opts["preset"] not in PRESETS:
        raise UavTwinError(f"[options] preset: expected one of {', '.join(PRESETS)}, got {opts['preset']!r}")
    scenario, mapping = cell_inputs(task)
    problem = make_problem(scenario, mapping)
    model_dir = Path(task["out"]) / "models" / task["id"]
    run = TrainRun(
        episodes=int(opts["episodes"]),
        seed=int(task["params"].get("seed", 0)),
        eval_every=int(opts["eval_every"]),
        checkpoint_every=int(opts["episodes"]),
        progress=False,
    )
    res = train_actor(problem, str(model_dir), PRESETS[opts["preset"]], run)
    _sched, info = _plan(task, "ddpg", scenario, mapping, model=str(model_dir), problem=problem)
    figures = _plan_figures(info)
    figures.update(model=str(model_dir), episodes=res["episodes"], train_s=round(float(res["wall_s"]), 2))
    return figures


def fly_cell(task: dict[str, Any]) -> dict[str, Any]:
    """Plan the day, then fly it in the twin at full speed (the hours in ``[options] hours``, e.g.
    "5-8"; all by default), logging to ``out/runs/<cell>/day.mcap``: the flown figures."""
    from uav_twin.missions.config import RunConfig
    from uav_twin.missions.executor import run_plan
    from uav_twin.missions.plan import make_plan
    from uav_twin.missions.ports import free_base_port
    from uav_twin.missions.window import parse_hours

    opts = task["options"]
    planner = _planner(task)
    scenario, mapping = cell_inputs(task)
    sched, info = _plan(task, planner, scenario, mapping)
    plan = make_plan(scenario, mapping, sched, generator={"policy": planner}, initial_wh=info.get("start_wh"))
    first, end_s = parse_hours(opts["hours"], plan.n_hours) if opts["hours"] else (0, None)
    log = Path(task["out"]) / "runs" / task["id"] / "day.mcap"
    log.parent.mkdir(parents=True, exist_ok=True)
    base = free_base_port(plan.n_uavs, ports=CELL_PORTS)
    res = run_plan(plan, log, RunConfig.headless(base, first_hour=first, end_s=end_s))
    tot = res.summary["totals"]
    return {
        **_plan_figures(info),
        "flown_objective": tot["objective"],
        "flown_served_users": tot["served_users"],
        "service_ok_hours": tot["service_ok_hours"],
        "schedule_followed": tot["schedule_followed"],
        "items_missed": tot["items_missed"],
        "messages": res.messages,
        "log": str(log),
    }


KIND_RUNNERS = {"plan": plan_cell, "size": size_cell, "train": train_cell, "run": fly_cell}
