"""The one energy model of uav-twin (paper Sec. II-C, Eq. 2-5 and Eq. 7).

Pure functions of a :class:`~twin.model.scenario.Scenario`, vectorised with numpy over the fleet.
The emulator, the planners and the evaluator all call this module; none restates it.

Units: power W, energy Wh, time of day in hours (``t``), durations in seconds where named
``*_s``, speeds m/s, altitude m.  Actions / levels: 0 ground, 1 serve, 2 charge.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uav_twin.twin.model.scenario import Scenario

GROUND, SERVE, CHARGE = 0, 1, 2
LEVEL_NAMES = ("ground", "serve", "charge")
SECONDS_PER_HOUR = 3600.0

Float = NDArray[np.float64]


# --------------------------------------------------------------------------- Eq. 2-3
def rotor_area(s: Scenario) -> float:
    """Total rotor disk area A = n_rotors * pi * r_d^2, m^2 (assumption A1)."""
    return s.airframe.n_rotors * np.pi * s.airframe.rotor_radius**2


def hover_velocity(s: Scenario) -> float:
    """Induced velocity in hover V_h = sqrt(W / (2 rho A)), m/s."""
    return float(np.sqrt(s.airframe.weight_n / (2.0 * s.airframe.rho * rotor_area(s))))


def level_power(s: Scenario, v_lv: ArrayLike = 0.0) -> Float:
    """P_lv of Eq. 2 (induced power) at level speed ``v_lv``, W."""
    af = s.airframe
    v = np.asarray(v_lv, dtype=float)
    vh = hover_velocity(s)
    coef = af.weight_n**2 / (np.sqrt(2.0) * af.rho * rotor_area(s))
    return coef / np.sqrt(v**2 + np.sqrt(v**4 + 4.0 * vh**4))


def profile_power(s: Scenario) -> float:
    """P_drag = C_D0 rho sigma A v_T^3 / 8, W; 0 when ``airframe.profile_drag`` is false."""
    af = s.airframe
    if not af.profile_drag:
        return 0.0
    return float(af.c_d0 * af.rho * af.sigma * rotor_area(s) * af.v_tip**3 / 8.0)


def kinematic_power(s: Scenario, v_lv: ArrayLike = 0.0, v_vt: ArrayLike = 0.0) -> Float:
    """P_kine = P_lv + W v_vt + P_drag (Eq. 2), W.  ``v_vt`` < 0 while descending."""
    v_vt = np.asarray(v_vt, dtype=float)
    return level_power(s, v_lv) + s.airframe.weight_n * v_vt + profile_power(s)


def total_power(s: Scenario, v_lv: ArrayLike = 0.0, v_vt: ArrayLike = 0.0) -> Float:
    """P_Tot = P_kine + P_tx + P_static (Eq. 3), W, for a UAV in the air."""
    return kinematic_power(s, v_lv, v_vt) + s.airframe.p_tx + s.airframe.p_static


def hover_power(s: Scenario) -> float:
    """Power to hold position in the air, W (227.42 W with the defaults)."""
    return float(total_power(s))


def climb_power(s: Scenario) -> float:
    """Power while climbing vertically at v_up, W."""
    return float(total_power(s, 0.0, s.airframe.v_up))


def descent_power(s: Scenario) -> float:
    """Power while descending vertically at v_dn, W (W * v_vt is negative, assumption A2)."""
    return float(total_power(s, 0.0, -s.airframe.v_dn))


def hold_power(s: Scenario, level: ArrayLike) -> Float:
    """Power to stay at ``level`` (0 on the ground, assumption A3; hover otherwise), W."""
    lv = np.asarray(level)
    return np.where(lv == GROUND, 0.0, hover_power(s))


# --------------------------------------------------------------------------- Eq. 4-5
def irradiance(s: Scenario, t: ArrayLike) -> Float:
    """Irradiance on the panel at the charging level, W/m^2; ``t`` in hours since 00:00 of the day.

    ``solar.model = "paper"``: I_rad(t) = max(0, I_max(-t^2/36 + 2t/3 - 3)) (Eq. 4), ``t`` mod 24;
    ``"clearsky"``: pvlib's clear-sky GHI at the site and date (:mod:`twin.model.solar`)."""
    if s.solar.model == "clearsky":
        from uav_twin.twin.model import solar

        ghi = solar.clearsky_ghi(*_clearsky_key(s)[:6])
        t_s = np.arange(ghi.size) * solar.STEP_S
        return np.interp(np.asarray(t, dtype=float) * 3600.0, t_s, ghi, left=0.0, right=0.0)
    tt = np.mod(np.asarray(t, dtype=float), 24.0)
    return np.maximum(0.0, s.solar.i_max * (-(tt**2) / 36.0 + 2.0 * tt / 3.0 - 3.0))


def _clearsky_key(s: Scenario) -> tuple:
    """The arguments of :func:`twin.model.solar.clearsky_cumulative` for scenario ``s``."""
    site, sol = s.site, s.solar
    n_days = max(2, -(-s.fleet.n_hours // 24) + 1)  # the horizon and the night after it
    return (
        site.origin_lat,
        site.origin_lon,
        site.origin_alt + s.levels.charge,
        site.date,
        site.timezone,
        n_days,
        sol.k_c,
        sol.eta_c,
        sol.panel_area,
    )


def _clearsky_power(s: Scenario) -> tuple[Float, Float, Float]:
    from uav_twin.twin.model import solar

    return solar.clearsky_cumulative(*_clearsky_key(s))


def _cloud(s: Scenario, t: ArrayLike) -> Float:
    """Per-hour cloud factor at time ``t`` (1 where the scenario gives none)."""
    tt = np.asarray(t, dtype=float)
    cf = s.solar.cloud_factor
    if not cf:
        return np.ones_like(tt)
    if len(cf) > 24:  # one factor per hour of a multi-day horizon (the last one holds after it)
        return np.asarray(cf, dtype=float)[np.clip(np.floor(tt).astype(int), 0, len(cf) - 1)]
    hour = np.floor(np.mod(tt, 24.0)).astype(int)
    table = np.ones(24)
    table[: len(cf)] = cf
    return table[np.clip(hour, 0, 23)]


def harvest_power(s: Scenario, t: ArrayLike) -> Float:
    """P_h(t) (Eq. 5), W, times the hour's cloud factor; harvest happens only at H_Chg."""
    sol = s.solar
    if sol.model == "clearsky":
        t_h, p, _ = _clearsky_power(s)
        return np.interp(np.asarray(t, dtype=float), t_h, p, left=0.0, right=0.0) * _cloud(s, t)
    i = irradiance(s, t)
    quad = sol.panel_area * sol.eta_c / sol.k_c * i**2
    lin = sol.panel_area * sol.eta_c * i
    p = np.where(i >= sol.k_c, lin, np.where(i > 0.0, quad, 0.0))
    return p * _cloud(s, t)


@lru_cache(maxsize=64)
def _harvest_consts(i_max: float, k_c: float, eta_c: float, area: float) -> tuple[float, float, float, float]:
    """(a_quad, a_lin, u_k, day_total_wh) for the exact integral of Eq. 5."""
    a_quad = area * eta_c * i_max**2 / k_c
    a_lin = area * eta_c * i_max
    u_k = 6.0 * np.sqrt(1.0 - k_c / i_max) if i_max > k_c else 0.0
    day = _cum_clear(np.array(6.0), a_quad, a_lin, u_k)
    return a_quad, a_lin, float(u_k), float(day)


def _q1(u: Float) -> Float:  # antiderivative of q(u) = 1 - u^2/36
    return u - u**3 / 108.0


def _q2(u: Float) -> Float:  # antiderivative of q(u)^2
    return u - u**3 / 54.0 + u**5 / 6480.0


def _cum_clear(u: Float, a_quad: float, a_lin: float, u_k: float) -> Float:
    """Clear-sky harvest (Wh) from 06:00 to 12:00 + u, exact; ``u`` is clipped to [-6, 6]."""
    u = np.clip(u, -6.0, 6.0)
    e = a_quad * (_q2(np.minimum(u, -u_k)) - _q2(np.array(-6.0)))
    e = e + a_lin * (_q1(np.clip(u, -u_k, u_k)) - _q1(np.array(-u_k)))
    e = e + a_quad * (_q2(np.clip(u, u_k, 6.0)) - _q2(np.array(u_k)))
    return e


def _cum_harvest_clear(s: Scenario, t: Float) -> Float:
    """Clear-sky harvest (Wh) from t = 0 to ``t`` (hours, any t >= 0), exact."""
    sol = s.solar
    if sol.model == "clearsky":
        t_h, _, cum = _clearsky_power(s)
        return np.interp(t, t_h, cum)
    if sol.i_max <= 0.0 or sol.eta_c <= 0.0 or sol.panel_area <= 0.0:
        return np.zeros_like(t)
    a_quad, a_lin, u_k, day = _harvest_consts(sol.i_max, sol.k_c, sol.eta_c, sol.panel_area)
    days = np.floor(t / 24.0)
    return days * day + _cum_clear(np.mod(t, 24.0) - 12.0, a_quad, a_lin, u_k)


def harvest_energy(s: Scenario, t0: ArrayLike, t1: ArrayLike) -> Float:
    """Energy harvested at the charging level from ``t0`` to ``t1`` (hours, t1 >= t0 >= 0), Wh.

    Exact: the integrand of Eq. 5 is piecewise polynomial in t.  Cloud factors, if any,
    weight each hour.
    """
    a = np.asarray(t0, dtype=float)
    b = np.maximum(np.asarray(t1, dtype=float), a)
    if not s.solar.cloud_factor:
        return _cum_harvest_clear(s, b) - _cum_harvest_clear(s, a)
    # Split at hour boundaries: sum_h cf[h] * harvest over [a, b] within hour h of the day.
    first = np.floor(np.min(a)) if a.size else 0.0
    last = np.ceil(np.max(b)) if b.size else 0.0
    hours = np.arange(first, max(last, first + 1.0))
    lo = np.maximum(a[..., None], hours)
    hi = np.minimum(b[..., None], hours + 1.0)
    hi = np.maximum(hi, lo)
    parts = _cum_harvest_clear(s, hi) - _cum_harvest_clear(s, lo)
    return np.sum(parts * _cloud(s, hours), axis=-1)


def charge_window(s: Scenario, p_hold: float, hour: int = 12) -> tuple[float, float]:
    """(t_on, t_off), hours since 00:00 of day 0: where harvest power exceeds ``p_hold`` on the day
    of hour ``hour``; (nan, nan) if never.

    Uses hour ``hour``'s cloud factor.  P_h is unimodal around noon, so the set is an interval.
    """
    sol = s.solar
    cf = float(_cloud(s, np.array(float(hour))))
    need = p_hold / cf if cf > 0 else np.inf
    if sol.model == "clearsky":
        return _clearsky_window(s, need, hour)
    a_lin = sol.panel_area * sol.eta_c
    if a_lin <= 0 or sol.i_max <= 0:
        return (np.nan, np.nan)
    if need >= a_lin * sol.k_c:
        i_star = need / a_lin
    else:
        i_star = np.sqrt(max(need, 0.0) * sol.k_c / a_lin)
    if i_star >= sol.i_max:
        return (np.nan, np.nan)
    u = 6.0 * np.sqrt(1.0 - i_star / sol.i_max)
    noon = 24.0 * np.floor(hour / 24.0) + 12.0  # the day of ``hour``
    return (noon - u, noon + u)


def _clearsky_window(s: Scenario, need_w: float, hour: int) -> tuple[float, float]:
    """The clear-sky day's (t_on, t_off), hours, where harvest power exceeds ``need_w`` (the day of
    ``hour``; linear between the sub-grid's points, as the power itself)."""
    t_h, p, _ = _clearsky_power(s)
    day = int(hour // 24)
    sel = (t_h >= 24.0 * day) & (t_h <= 24.0 * (day + 1))
    tt, pp = t_h[sel], p[sel] - need_w
    above = np.flatnonzero(pp > 0.0)
    if not np.isfinite(need_w) or above.size == 0:
        return (np.nan, np.nan)
    i, j = int(above[0]), int(above[-1])
    t_on = tt[i] if i == 0 else tt[i - 1] + (tt[i] - tt[i - 1]) * (-pp[i - 1]) / (pp[i] - pp[i - 1])
    t_off = tt[j] if j == tt.size - 1 else tt[j] + (tt[j + 1] - tt[j]) * pp[j] / (pp[j] - pp[j + 1])
    return (float(t_on), float(t_off))


# --------------------------------------------------------------------------- Eq. 7 and moves
def e_min(s: Scenario, action: ArrayLike) -> Float:
    """E_min(a) (Eq. 7): energy to climb from level ``a`` to H_Chg at v_up, Wh."""
    a = np.asarray(action)
    heights = np.asarray(s.heights)
    dh = s.levels.charge - heights[a]
    return dh / s.airframe.v_up * climb_power(s) / SECONDS_PER_HOUR


def transit_time(s: Scenario, a: ArrayLike, b: ArrayLike) -> Float:
    """Seconds to move vertically from level ``a`` to level ``b`` (climb v_up, descend v_dn)."""
    heights = np.asarray(s.heights)
    dh = heights[np.asarray(b)] - heights[np.asarray(a)]
    return np.where(dh >= 0, dh / s.airframe.v_up, -dh / s.airframe.v_dn)


def transit_energy(s: Scenario, a: ArrayLike, b: ArrayLike) -> Float:
    """Energy of the vertical move from ``a`` to ``b``, Wh."""
    heights = np.asarray(s.heights)
    dh = heights[np.asarray(b)] - heights[np.asarray(a)]
    p = np.where(dh >= 0, climb_power(s), descent_power(s))
    return p * transit_time(s, a, b) / SECONDS_PER_HOUR


# --------------------------------------------------------------------------- the hourly table
@dataclass(frozen=True)
class TransitionTable:
    """For moving from level ``a`` to level ``b`` at the start of hour ``t``: arrays [t, a, b].

    ``used_wh`` is transit plus holding for the rest of the hour; ``harvest_wh`` is harvest
    after arrival (before any capacity clipping); ``peak_wh`` / ``low_wh`` are the highest /
    lowest net energy (harvest - used) reached within the hour, relative to its start, which
    make the battery cap exact in :meth:`step`.
    """

    transit_s: Float
    used_wh: Float
    harvest_wh: Float
    peak_wh: Float
    low_wh: Float
    hold_w: Float  # [b]
    e_min_wh: Float  # [a]
    capacity_wh: float

    @property
    def n_hours(self) -> int:
        return int(self.used_wh.shape[0])

    def step(
        self,
        t: ArrayLike,
        a_prev: ArrayLike,
        a: ArrayLike,
        e0: ArrayLike,
        capacity_wh: ArrayLike | None = None,
    ) -> tuple[Float, Float, Float, Float]:
        """Battery over hour ``t`` for moves a_prev -> a from battery ``e0`` (Wh), vectorised.

        Returns (e_end, harvest stored, energy used, lowest battery within the hour), Wh.
        The battery is clipped at capacity exactly (upper reflection of the net-energy path): the
        scenario's, or ``capacity_wh`` per UAV (a battery that holds less after a fault).
        """
        idx = (np.asarray(t), np.asarray(a_prev), np.asarray(a))
        e0 = np.asarray(e0, dtype=float)
        used = self.used_wh[idx]
        net = self.harvest_wh[idx] - used
        cap = self.capacity_wh if capacity_wh is None else np.asarray(capacity_wh, dtype=float)
        spill = np.maximum(0.0, e0 + self.peak_wh[idx] - cap)
        e_end = e0 + net - spill
        stored = self.harvest_wh[idx] - spill
        e_low = np.minimum(e0 + self.low_wh[idx], e_end)
        return e_end, stored, used, e_low


def transition_table(s: Scenario) -> TransitionTable:
    """Build the [n_hours, 3, 3] table for scenario ``s`` (exact, no time stepping)."""
    T = s.fleet.n_hours
    t = np.arange(T, dtype=float)[:, None, None]
    a = np.arange(3)[None, :, None]
    b = np.arange(3)[None, None, :]
    tr_s = np.broadcast_to(transit_time(s, a, b), (T, 3, 3)).astype(float)
    tr_wh = np.broadcast_to(transit_energy(s, a, b), (T, 3, 3)).astype(float)
    hold = hold_power(s, np.arange(3)).astype(float)
    hold_b = np.broadcast_to(hold[None, None, :], (T, 3, 3))
    rest_h = 1.0 - tr_s / SECONDS_PER_HOUR
    used = tr_wh + hold_b * rest_h
    arrive = t + tr_s / SECONDS_PER_HOUR
    charging = np.broadcast_to(b == CHARGE, (T, 3, 3))
    harvest = np.where(charging, harvest_energy(s, arrive, t + 1.0), 0.0)

    # Net path: decreasing during transit; at the charging level it rises only on the
    # charge window (t_on, t_off).  Its maximum is at the start (0) or at clip(t_off);
    # its minimum at the arrival, at clip(t_on) or at the end.
    peak = np.zeros((T, 3, 3))
    low = harvest - used  # monotone paths: the lowest point is the end of the hour
    p_chg = float(hold[CHARGE])
    for h in range(T):
        t_on, t_off = charge_window(s, p_chg, h)
        for ai in range(3):
            arr = h + tr_s[h, ai, CHARGE] / SECONDS_PER_HOUR

            def net_at(x: float, h: int = h, ai: int = ai, arr: float = arr) -> float:
                gain = float(harvest_energy(s, arr, x))
                return -tr_wh[h, ai, CHARGE] - p_chg * (x - arr) + gain

            if np.isnan(t_off):
                x_peak = x_low = arr
            else:
                x_peak = min(max(t_off, arr), h + 1.0)
                x_low = min(max(t_on, arr), h + 1.0)
            peak[h, ai, CHARGE] = max(0.0, net_at(x_peak))
            low[h, ai, CHARGE] = min(-tr_wh[h, ai, CHARGE], net_at(x_low), net_at(h + 1.0))
    return TransitionTable(
        transit_s=tr_s,
        used_wh=used,
        harvest_wh=harvest,
        peak_wh=peak,
        low_wh=low,
        hold_w=hold,
        e_min_wh=e_min(s, np.arange(3)).astype(float),
        capacity_wh=float(s.battery.capacity_wh),
    )


def charging_pays(s: Scenario, table: TransitionTable | None = None) -> NDArray[np.bool_]:
    """Per hour: True where a UAV already at H_Chg gains more than it spends (harvest > hold)."""
    tab = table if table is not None else transition_table(s)
    return tab.harvest_wh[:, CHARGE, CHARGE] > tab.used_wh[:, CHARGE, CHARGE]


# --------------------------------------------------------------------------- level legs
def level_flight_power(s: Scenario) -> float:
    """Power in level flight at v_lv, W (Eq. 2-3 with v_vt = 0; below hover power)."""
    return float(total_power(s, s.airframe.v_lv, 0.0))


def level_leg_delta_wh(s: Scenario, distance_m: ArrayLike) -> Float:
    """Energy of flying ``distance_m`` level at v_lv instead of hovering that long, Wh (<= 0).

    A serving UAV that repositions within an hour flies its leg at ``level_flight_power`` for
    ``distance_m / v_lv`` seconds of the hour instead of holding at hover power (assumption A5).
    """
    d = np.asarray(distance_m, dtype=float)
    return (level_flight_power(s) - hover_power(s)) * (d / s.airframe.v_lv) / SECONDS_PER_HOUR
