"""Local ENU frame about the scenario origin, converted with pymap3d (cached: it is slow)."""

from __future__ import annotations

import pymap3d

from uav_twin.twin.model.scenario import Scenario


class LocalFrame:
    """ENU metres (x east, y north, up) about ``site.origin_lat/lon/alt``."""

    def __init__(self, s: Scenario, cache_size: int = 4096):
        self.lat0 = s.site.origin_lat
        self.lon0 = s.site.origin_lon
        self.alt0 = s.site.origin_alt
        self._cache: dict[tuple[float, float, float], tuple[float, float]] = {}
        self._cache_size = cache_size

    def to_geodetic(self, x: float, y: float, up: float) -> tuple[float, float]:
        """(lat, lon) in degrees of the local point (x, y, up), m."""
        key = (round(x, 3), round(y, 3), round(up, 3))
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        lat, lon, _h = pymap3d.enu2geodetic(x, y, up, self.lat0, self.lon0, self.alt0)
        val = (float(lat), float(lon))
        if len(self._cache) >= self._cache_size:
            self._cache.clear()
        self._cache[key] = val
        return val

    def to_local(self, lat: float, lon: float, up: float = 0.0) -> tuple[float, float]:
        """(x, y) in metres of a geodetic point at height ``up`` above the origin's ground."""
        e, n, _u = pymap3d.geodetic2enu(lat, lon, self.alt0 + up, self.lat0, self.lon0, self.alt0)
        return float(e), float(n)
