"""``uav-twin calibrate``: fit the airframe of the energy model (Eq. 2-3) to a vehicle's flight logs.

A log is split into phases by its vertical and horizontal speeds and altitude (ground, hover at each
level, climb, descent, level flight); the measured electrical power of the airborne samples is fitted
by bounded least squares with :func:`twin.model.physics.total_power` at each sample's speeds.  Of the
airframe only three combinations are identifiable from power (assumption A20):

* ``weight_n``: the slope of power in the vertical speed (the W v_vt term): climbs or descents;
* ``rotor_radius`` (with ``rho`` and ``n_rotors`` fixed: only rho*A enters): the induced power's fall
  with level speed (V_h): level flight;
* ``p_static``: the constant the rest leaves in hover; ``p_tx`` and the profile drag P_drag are
  constants too, indistinguishable from it, and keep the scenario's values.

Units: W, N, m, m/s, s; battery Wh.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uav_twin.tools.calib_logs import Flight, Float
from uav_twin.twin.model import physics
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import Scenario, save_scenario

#: The fitted airframe fields, their bounds and what flight identifies each.
FITTED = {
    "weight_n": ((0.1, 1e5), "climb", "climbs or descents of at least {need:.0f} s (e.g. 30 m at v_up)"),
    "rotor_radius": ((0.01, 10.0), "level", "a level leg of at least {need:.0f} s at a steady speed"),
    "p_static": ((0.0, 1e5), "hover", "a hover of at least {need:.0f} s at any altitude"),
}
#: Airframe fields kept at the scenario's values, and why.
FIXED = {
    "rho": "only rho*A enters Eq. 2: rotor_radius carries it",
    "n_rotors": "only rho*A enters Eq. 2: rotor_radius carries it",
    "c_d0": "P_drag is a constant in power: p_static carries it",
    "sigma": "P_drag is a constant in power: p_static carries it",
    "v_tip": "P_drag is a constant in power: p_static carries it",
    "profile_drag": "P_drag is a constant in power: p_static carries it",
    "p_tx": "a constant in power: p_static carries it",
    "v_lv": "an operating speed of the plan, not a power parameter",
    "v_up": "an operating speed of the plan, not a power parameter",
    "v_dn": "an operating speed of the plan, not a power parameter",
}
#: Seconds of each phase kind a fitted parameter needs.
NEED_S = {"climb": 10.0, "level": 10.0, "hover": 20.0}

V_Z_MOVE = 0.25  # m/s: climbing or descending above this vertical speed
V_H_MOVE = 1.0  # m/s: level flight above this horizontal speed
GROUND_M = 1.5  # m above the log's lowest sample: on the ground
MAX_GAP_S = 30.0  # s: the most one sample stands for
TRIM_S = 2.0  # s at each end of a phase left out of the fit (accelerations, sampling edges)


@dataclass(frozen=True)
class Phases:
    """Per sample: the phase name and whether the sample enters the fit."""

    name: tuple[str, ...]
    fit: np.ndarray  # bool
    kind: tuple[str, ...]  # ground / hover / climb / descent / level


def split_phases(f: Flight, level_tol_m: float = 5.0) -> Phases:
    """Label every sample of ``f``: ground, hover <alt> m, climb, descent, level.  Samples within
    :data:`TRIM_S` of a phase change, on the ground or drawing no power (a charger outweighing the
    draw) do not enter the fit."""
    kind = np.where(
        f.v_z > V_Z_MOVE,
        "climb",
        np.where(f.v_z < -V_Z_MOVE, "descent", np.where(f.v_h > V_H_MOVE, "level", "hover")),
    ).astype(object)
    low = f.alt_m < GROUND_M
    kind[low & ((np.abs(f.v_z) <= V_Z_MOVE) | (f.power_w <= 0.0))] = "ground"
    names = kind.copy()
    hover = np.flatnonzero(kind == "hover")
    levels: list[float] = []
    for i in hover:  # one name per hover level, in order of first visit
        near = [lv for lv in levels if abs(lv - f.alt_m[i]) <= level_tol_m]
        if not near:
            levels.append(float(f.alt_m[i]))
            near = [levels[-1]]
        names[i] = f"hover {near[0]:.0f} m"
    change = np.flatnonzero(names[1:] != names[:-1])
    edges = np.concatenate([f.t_s[change], f.t_s[change + 1], f.t_s[:1], f.t_s[-1:]])
    near_edge = np.zeros(f.t_s.size, dtype=bool)
    for e in edges:
        near_edge |= np.abs(f.t_s - e) < TRIM_S
    fit = (kind != "ground") & ~near_edge & (f.power_w > 0.0)
    return Phases(tuple(names), fit, tuple(kind))


def sample_seconds(f: Flight) -> Float:
    """The seconds each sample stands for: its share of the gaps to its neighbours, at most
    :data:`MAX_GAP_S` (a log that pauses between phases does not stretch them)."""
    dt = np.gradient(f.t_s) if f.t_s.size > 1 else np.zeros(f.t_s.size)
    return np.minimum(dt, MAX_GAP_S)


def _phase_seconds(f: Flight, ph: Phases) -> dict[str, float]:
    """Seconds of fitted samples per phase kind."""
    dt = sample_seconds(f)
    kinds = np.asarray(ph.kind)
    out = {}
    for k in ("hover", "climb", "descent", "level"):
        out[k] = float(np.sum(dt[(kinds == k) & ph.fit]))
    out["climb"] += out.pop("descent")
    return out


def with_airframe(base: Scenario, **fields: float) -> Scenario:
    """``base`` with airframe fields replaced (no re-validation: the fit's inner loop)."""
    return dataclasses.replace(base, airframe=dataclasses.replace(base.airframe, **fields))


def model_power(s: Scenario, f: Flight, ph: Phases) -> Float:
    """The model's power at each sample of ``f`` (0 on the ground, assumption A3), W."""
    p = physics.total_power(s, f.v_h, f.v_z)
    return np.where(np.asarray(ph.kind) == "ground", 0.0, p)


@dataclass(frozen=True)
class Fit:
    """The fitted scenario, its parameters with one-sigma uncertainty, and the samples."""

    scenario: Scenario
    values: dict[str, float]
    sigma: dict[str, float]
    initial: dict[str, float]
    fixed: dict[str, str]
    flights: tuple[Flight, ...]
    phases: tuple[Phases, ...]
    capacity_wh: float | None

    def modelled(self) -> list[Float]:
        return [model_power(self.scenario, f, ph) for f, ph in zip(self.flights, self.phases, strict=True)]


def _free(seconds: dict[str, float], fix: set[str]) -> list[str]:
    """The parameters to fit; a missing phase is bad input naming the flight that adds it."""
    free = []
    for name, (_, kind, flight) in FITTED.items():
        if name in fix:
            continue
        if seconds[kind] < NEED_S[kind]:
            label = "climb or descent" if kind == "climb" else kind
            raise UavTwinError(
                f"too little {label} in the logs to fit airframe.{name} ({seconds[kind]:.0f} s): "
                f"add a flight with {flight.format(need=NEED_S[kind])}, "
                f"or pass --fix {name} to keep the scenario's"
            )
        free.append(name)
    return free


def fit_flights(flights: list[Flight], base: Scenario, fix: set[str] | None = None) -> Fit:
    """Fit the identifiable airframe fields of ``base`` to the flights' measured power."""
    from scipy.optimize import least_squares

    fix = set(fix or ())
    unknown = fix - set(FITTED)
    if unknown:
        raise UavTwinError(f"--fix {','.join(sorted(unknown))}: expected some of {', '.join(FITTED)}")
    phases = [split_phases(f) for f in flights]
    seconds = {k: 0.0 for k in NEED_S}
    for f, ph in zip(flights, phases, strict=True):
        for k, v in _phase_seconds(f, ph).items():
            seconds[k] += v
    free = _free(seconds, fix)
    if not free:
        raise UavTwinError("--fix: every fitted parameter is fixed; leave at least one free")
    v_h = np.concatenate([f.v_h[ph.fit] for f, ph in zip(flights, phases, strict=True)])
    v_z = np.concatenate([f.v_z[ph.fit] for f, ph in zip(flights, phases, strict=True)])
    meas = np.concatenate([f.power_w[ph.fit] for f, ph in zip(flights, phases, strict=True)])
    x0 = np.array([float(getattr(base.airframe, n)) for n in free])
    lo = np.array([FITTED[n][0][0] for n in free])
    hi = np.array([FITTED[n][0][1] for n in free])
    x0 = np.clip(x0, lo, hi)

    def resid(x: Float) -> Float:
        s = with_airframe(base, **dict(zip(free, map(float, x), strict=True)))
        return physics.total_power(s, v_h, v_z) - meas

    sol = least_squares(resid, x0, bounds=(lo, hi), x_scale="jac", method="trf")
    dof = max(1, meas.size - len(free))
    s2 = float(np.sum(sol.fun**2)) / dof
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * s2
        sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        sig = np.full(len(free), np.inf)
    values = dict(zip(free, map(float, sol.x), strict=True))
    caps = [f.capacity_wh for f in flights if f.capacity_wh]
    cap = float(np.median(caps)) if caps else None
    fitted = _checked(base, values, cap)
    fixed = {**FIXED, **{n: "fixed by --fix" for n in fix}}
    return Fit(
        scenario=fitted,
        values=values,
        sigma=dict(zip(free, map(float, sig), strict=True)),
        initial={n: float(getattr(base.airframe, n)) for n in free},
        fixed=fixed,
        flights=tuple(flights),
        phases=tuple(phases),
        capacity_wh=cap,
    )


def _checked(base: Scenario, values: dict[str, float], cap: float | None) -> Scenario:
    """The fitted scenario through the scenario's own checks (ranges, consistency)."""
    changes: dict[str, Any] = {f"airframe.{k}": v for k, v in values.items()}
    if cap:
        changes["battery.capacity_wh"] = cap
        changes["battery.initial_wh"] = min(base.battery.initial_wh, cap)
    return base.override(**changes)


def phase_table(fit: Fit) -> list[dict[str, Any]]:
    """Per phase name: seconds, samples, mean measured and modelled power and the residual RMS, W."""
    rows: dict[str, dict[str, Any]] = {}
    for f, ph, mod in zip(fit.flights, fit.phases, fit.modelled(), strict=True):
        dt = sample_seconds(f)
        names = np.asarray(ph.name)
        for name in dict.fromkeys(ph.name):
            sel = names == name
            r = rows.setdefault(name, {"phase": name, "seconds": 0.0, "m": [], "p": [], "fit": 0})
            r["seconds"] += float(np.sum(dt[sel]))
            r["fit"] += int(np.sum(sel & ph.fit))
            use = sel & ph.fit if np.any(sel & ph.fit) else sel
            r["m"].append(f.power_w[use])
            r["p"].append(mod[use])
    out = []
    for r in rows.values():
        m, p = np.concatenate(r.pop("m")), np.concatenate(r.pop("p"))
        out.append(
            {
                **r,
                "seconds": round(r["seconds"], 1),
                "measured_w": round(float(m.mean()), 3),
                "model_w": round(float(p.mean()), 3),
                "residual_w": round(float((m - p).mean()), 3),
                "rms_w": round(float(np.sqrt(np.mean((m - p) ** 2))), 3),
            }
        )
    return out


def fit_json(fit: Fit, out: Path | None) -> dict[str, Any]:
    """The ``--json`` document: phases, parameters (value, sigma, initial), fixed fields, battery."""
    params = {
        f"airframe.{n}": {
            "value": round(v, 6),
            "sigma": round(fit.sigma[n], 6),
            "initial": fit.initial[n],
        }
        for n, v in fit.values.items()
    }
    af = fit.scenario.airframe
    return {
        "out": str(out) if out else None,
        "logs": [f.name for f in fit.flights],
        "phases": phase_table(fit),
        "parameters": params,
        "fixed": {f"airframe.{k}": v for k, v in fit.fixed.items()},
        "battery": {"capacity_wh": fit.capacity_wh, "source": "log" if fit.capacity_wh else "scenario"},
        "hover_power_w": round(physics.hover_power(fit.scenario), 3),
        "climb_power_w": round(physics.climb_power(fit.scenario), 3),
        "level_flight_power_w": round(physics.level_flight_power(fit.scenario), 3),
        "mass_kg": round(af.weight_n / 9.8, 4),
    }


def write_fit(fit: Fit, out: Path) -> None:
    """Write the fitted scenario (TOML, or JSON by suffix); it loads with ``load_scenario``."""
    save_scenario(fit.scenario, out)
