"""The battery of one emulated UAV, integrated exactly: a phase at constant power, with solar harvest
when the vehicle holds at the charging level (split where harvest minus hover changes sign, so the
battery is clipped at capacity exactly), and the instant it runs empty.

:class:`Energy` is the half of :class:`twin.emulator.vehicle.Vehicle` that spends and stores energy (a mixin:
the vehicle owns the state named below); :func:`critical_times` is the day's sign changes.
"""

from __future__ import annotations

import bisect
import math
from functools import lru_cache

import numpy as np

from uav_twin.twin.model import physics as ph
from uav_twin.twin.model.scenario import Scenario


class Energy:
    """Battery bookkeeping of :class:`twin.emulator.vehicle.Vehicle` (Wh; times in simulated s)."""

    s: Scenario
    cap: float
    battery_wh: float
    used_wh: float
    harvested_wh: float
    spilled_wh: float
    deficit_wh: float
    failed: bool
    power_w: float
    _crit: list[float]

    def _spend(self, t0: float, t1: float, p: float, harvest: bool) -> float | None:
        """Integrate the battery from t0 to t1 at power ``p`` (W), harvesting if asked.

        Exact: returns the instant the battery reaches zero (it stays at zero), else None.
        """
        self.power_w = p
        if t1 <= t0:
            return None
        if self.failed:
            self.deficit_wh += p * (t1 - t0) / 3600.0
            return None
        if not harvest:
            need = p * (t1 - t0) / 3600.0
            if need <= self.battery_wh:
                self.battery_wh -= need
                self.used_wh += need
                return None
            te = t0 + self.battery_wh * 3600.0 / p
            self.used_wh += self.battery_wh
            self.battery_wh = 0.0
            return te
        s = self.s
        a = t0
        while a < t1:
            b = min(t1, self._next_crit(a))
            h = float(ph.harvest_energy(s, a / 3600.0, b / 3600.0))
            u = p * (b - a) / 3600.0
            e = self.battery_wh + h - u
            if e > self.cap:
                self.spilled_wh += e - self.cap
                self.harvested_wh += h - (e - self.cap)
                e = self.cap
            elif e < 0.0:
                te = self._empty_time(a, b, p)
                self.used_wh += p * (te - a) / 3600.0
                self.harvested_wh += float(ph.harvest_energy(s, a / 3600.0, te / 3600.0))
                self.battery_wh = 0.0
                return te
            else:
                self.harvested_wh += h
            self.used_wh += u
            self.battery_wh = e
            a = b
        return None

    def _next_crit(self, t: float) -> float:
        """The first instant after ``t`` where harvest - hover may change sign (or an hour starts,
        past the precomputed days)."""
        crit = self._crit
        i = bisect.bisect_right(crit, t)
        if i < len(crit):
            return crit[i]
        return (math.floor(t / 3600.0) + 1) * 3600.0

    def _empty_time(self, a: float, b: float, p: float) -> float:
        """Instant in [a, b] where battery + harvest - p*t reaches zero (net rate < 0 there)."""
        e0 = self.battery_wh
        lo, hi = a, b
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            e = e0 + float(ph.harvest_energy(self.s, a / 3600.0, mid / 3600.0)) - p * (mid - a) / 3600.0
            if e > 0.0:
                lo = mid
            else:
                hi = mid
            if hi - lo < 1e-6:
                break
        return hi


@lru_cache(maxsize=32)
def critical_times(s: Scenario, p_hold: float) -> list[float]:
    """Seconds since 00:00 of day 0 where harvest - p_hold may change sign (and hour edges with
    clouds), over the horizon's days and the day after; :meth:`Energy._next_crit` steps by hours
    past them."""
    out: list[float] = [0.0]
    cloudy = bool(s.solar.cloud_factor)
    for h in range(24 * (s.n_days + 1)):
        if cloudy:
            out.append(h * 3600.0)
        t_on, t_off = ph.charge_window(s, p_hold, h)
        for tt in (t_on, t_off):
            if np.isfinite(tt) and h <= tt < h + 1:
                out.append(float(tt) * 3600.0)
    return sorted(set(out))
