"""The fleet's one simulated clock.

Simulated time ``now()`` is seconds since 00:00 local time (``scenario.site.timezone``, UTC by
default) of ``scenario.site.date``.  With a finite
``speed`` it runs ``speed`` times faster than the wall clock (``time.monotonic``); with
``speed=None`` ("max") the fleet loop drives it forward as fast as the vehicles allow
(:meth:`SimClock.advance_to`).  A paused clock stands still until :meth:`resume`.

Thread-safe: the fleet thread advances it, any thread may read it or resume it.
"""

from __future__ import annotations

import math
import threading
import time

from uav_twin.twin.model.errors import UavTwinError


def parse_speed(value: str | float | None) -> float | None:
    """``'max'`` / ``None`` -> None; a positive finite number -> float; else UavTwinError."""
    if value is None:
        return None
    if isinstance(value, str):
        text = value.strip().lower()
        if text == "max":
            return None
        try:
            value = float(text)
        except ValueError:
            raise UavTwinError(f"--speed: expected a positive number or 'max', got {value!r}") from None
    speed = float(value)
    if not math.isfinite(speed) or speed <= 0.0:
        raise UavTwinError(f"--speed: expected a positive number or 'max', got {value!r}")
    return speed


class SimClock:
    """Simulated seconds since 00:00 of ``date`` in ``timezone``, from ``t0`` (s); ``speed=None``
    means as fast as possible."""

    def __init__(
        self,
        date: str,
        speed: float | None = 720.0,
        start_paused: bool = False,
        t0: float = 0.0,
        timezone: str = "UTC",
    ):
        from uav_twin.twin.model.solar import site_midnight_unix

        #: unix time (s) of 00:00 local time (``timezone``) of the simulated day
        self.epoch_unix: float = float(round(site_midnight_unix(date, timezone)))
        self.speed: float | None = parse_speed(speed)
        self._lock = threading.Lock()
        self._sim0 = float(t0)  # simulated time at the wall reference (or the driven time in max mode)
        self._wall0 = time.monotonic()
        self._paused = bool(start_paused)
        self._limit: float | None = None  # max mode: never advance past this (backpressure)

    # ------------------------------------------------------------------ reading
    @property
    def is_max(self) -> bool:
        return self.speed is None

    @property
    def paused(self) -> bool:
        return self._paused

    def now(self) -> float:
        """Simulated seconds since 00:00 UTC of the simulated day."""
        if self._paused or self.speed is None:
            return self._sim0
        return self._sim0 + (time.monotonic() - self._wall0) * self.speed

    def wall_until(self, sim_t: float) -> float:
        """Wall seconds from now until simulated time ``sim_t`` (inf when paused or in max mode)."""
        if self._paused or self.speed is None:
            return math.inf
        return max(0.0, (sim_t - self.now()) / self.speed)

    # ------------------------------------------------------------------ control
    def resume(self) -> None:
        """Start (or restart) the clock; a no-op when it runs."""
        with self._lock:
            if self._paused:
                self._wall0 = time.monotonic()
                self._paused = False

    def set_limit(self, sim_t: float | None) -> None:
        """Max mode: never advance past simulated time ``sim_t`` (None = no limit, the default).

        Backpressure for a client that cannot keep up: move the limit forward as you consume
        telemetry.  Ignored at a finite speed (the wall clock rules there).
        """
        self._limit = None if sim_t is None else float(sim_t)

    @property
    def at_limit(self) -> bool:
        return self.speed is None and self._limit is not None and self._sim0 >= self._limit

    def advance_to(self, sim_t: float) -> None:
        """Max mode only: move the driven clock forward to ``sim_t`` (never backwards)."""
        if self.speed is not None or self._paused:
            return
        lim = self._limit
        if lim is not None and sim_t > lim:
            sim_t = lim
        if sim_t > self._sim0:
            self._sim0 = sim_t
