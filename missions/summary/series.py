"""One quantity of one UAV over the day, sampled from telemetry, with its values at the hour
boundaries (:class:`HourSeries`)."""

from __future__ import annotations

import math

from uav_twin.missions.summary.schema import MAX_GAP_S


class HourSeries:
    """Samples (t, v) of one quantity of one UAV (t in sim s since hour 0), with values at hour
    boundaries interpolated: ``at_b[b]`` is the value at ``b * 3600`` s (the end of hour ``b - 1``),
    ``gaps`` the boundaries inside a telemetry gap longer than :data:`MAX_GAP_S` (interpolated, not
    seen)."""

    __slots__ = ("_next_b", "_prev_t", "_prev_v", "_step", "at_b", "gaps", "t", "v")

    def __init__(self, n_hours: int, step: bool = False):
        self.t: list[float] = []
        self.v: list[float] = []
        self._prev_t = -math.inf
        self._prev_v = math.nan
        self._next_b = 1  # boundary index: b * 3600 s (end of hour b - 1)
        self.at_b = [math.nan] * (n_hours + 1)  # value at b * 3600 (at_b[0] = first sample)
        self._step = step  # step: hold the last value (levels); else linear interpolation
        self.gaps: set[int] = set()  # boundaries inside a telemetry gap > MAX_GAP_S (interpolated, not seen)

    def add(self, t: float, v: float) -> list[int]:
        """Add a sample; returns the boundaries it completed."""
        done = []
        if t < self._prev_t:
            return done  # out of order sample: ignore
        if not self.t:  # first sample: boundaries before it were not observed (attach, cut log)
            if t <= 0.0:
                self.at_b[0] = v
            while self._next_b < len(self.at_b) and self._next_b * 3600.0 < t:
                self._next_b += 1
        while self._next_b < len(self.at_b) and t >= self._next_b * 3600.0:
            b = self._next_b * 3600.0
            if t != b and self.t and t - self._prev_t > MAX_GAP_S:
                self.gaps.add(self._next_b)  # the link was silent across it: a value in between, not seen
            if t == b or not self.t:
                self.at_b[self._next_b] = v
            elif self._step:
                self.at_b[self._next_b] = self._prev_v
            else:
                w = (b - self._prev_t) / (t - self._prev_t)
                self.at_b[self._next_b] = self._prev_v + w * (v - self._prev_v)
            done.append(self._next_b)
            self._next_b += 1
        self.t.append(t)
        self.v.append(v)
        self._prev_t, self._prev_v = t, v
        return done
