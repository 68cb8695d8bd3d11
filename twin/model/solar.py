"""Clear-sky irradiance at the site and date (``solar.model = "clearsky"``), from pvlib.

The panel is horizontal at the charging level H_Chg above the site's ground, so the irradiance
is pvlib's clear-sky global horizontal irradiance (GHI, Ineichen-Perez with the site's monthly
Linke turbidity climatology) at the site's latitude and longitude and at altitude
``site.origin_alt + levels.charge`` (pvlib's altitude terms: a thinner air mass above the panel).
The day is the scenario's ``site.date`` in ``site.timezone``; time ``t`` is hours since local
midnight of that date.  The irradiance is sampled every :data:`STEP_S` seconds and taken as
piecewise linear between samples; the harvest power (Eq. 5 of that irradiance) is taken as
piecewise linear on a sub-grid of :data:`SUB` points per step, and the power, its integral (the
harvest energy, exact for that piecewise-linear power) and the charge window all come from that
one sub-grid, so they agree exactly.  Everything reads it through :mod:`twin.model.physics`.
"""

from __future__ import annotations

import warnings
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

STEP_S = 60.0  # irradiance sample spacing, s
SUB = 4  # harvest-power samples per irradiance step (the integral of Eq. 5's quadratic branch)


def site_midnight_unix(date: str, timezone: str) -> float:
    """Unix time (s) of 00:00 local time of ``date`` (YYYY-MM-DD) in IANA ``timezone``."""
    import datetime as dt
    from zoneinfo import ZoneInfo

    day = dt.date.fromisoformat(date)
    return dt.datetime(day.year, day.month, day.day, tzinfo=ZoneInfo(timezone)).timestamp()


@lru_cache(maxsize=32)
def clearsky_ghi(
    lat: float, lon: float, alt_m: float, date: str, timezone: str, n_days: int
) -> NDArray[np.float64]:
    """Clear-sky GHI, W/m^2, at t = 0, STEP_S, ..., n_days x 86400 s after local midnight of ``date``."""
    import pandas as pd
    import pvlib

    t0 = pd.Timestamp(site_midnight_unix(date, timezone), unit="s", tz="UTC")
    times = t0 + pd.to_timedelta(np.arange(int(n_days * 86400 / STEP_S) + 1) * STEP_S, unit="s")
    loc = pvlib.location.Location(lat, lon, tz="UTC", altitude=alt_m)
    with warnings.catch_warnings():  # pvlib's own pandas deprecations are not the user's concern
        warnings.simplefilter("ignore", FutureWarning)
        warnings.simplefilter("ignore", DeprecationWarning)
        cs = loc.get_clearsky(pd.DatetimeIndex(times), model="ineichen")
    return np.clip(cs["ghi"].to_numpy(dtype=float), 0.0, None)


def panel_power(irr: NDArray[np.float64], k_c: float, eta_c: float, area: float) -> NDArray[np.float64]:
    """Eq. 5: harvest power (W) of irradiance ``irr`` (W/m^2): linear above K_c, quadratic below."""
    lin = area * eta_c * irr
    return np.where(irr >= k_c, lin, np.where(irr > 0.0, lin * irr / k_c, 0.0))


@lru_cache(maxsize=32)
def clearsky_cumulative(
    lat: float,
    lon: float,
    alt_m: float,
    date: str,
    timezone: str,
    n_days: int,
    k_c: float,
    eta_c: float,
    area: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(t_h on the sub-grid, harvest power W there, cumulative harvest Wh there) from local midnight."""
    ghi = clearsky_ghi(lat, lon, alt_m, date, timezone, n_days)
    t_s = np.arange(ghi.size) * STEP_S
    fine = np.linspace(0.0, t_s[-1], (ghi.size - 1) * SUB + 1)
    p = panel_power(np.interp(fine, t_s, ghi), k_c, eta_c, area)
    dt_h = np.diff(fine) / 3600.0
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * dt_h)])
    return fine / 3600.0, p, cum
