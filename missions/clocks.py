"""The plan's time of each vehicle's messages.

Every message is logged and summarised at the plan's simulated time (UTC of the plan's day, ns).  Each
vehicle's time base is fixed at its first contact, from its own clock, as its dialect says:

- a vehicle whose SYSTEM_TIME UTC runs on simulated time (the twin, ArduCopter SITL): a clock already on
  the plan's day and not past the window's start (the twin; an ArduCopter started with ``--start-time``)
  is the plan's; any other is shifted by whole seconds so that its UTC then is the window's start
  (``start_s``);
- a vehicle whose UTC follows the host clock (PX4): its boot is the window's start when it was started
  for the window (a young ``time_boot_ms``), else its ``time_boot_ms`` then is.

Messages carrying ``time_boot_ms`` are stamped exactly, the others with the vehicle's latest time;
before a vehicle's base is known, the window's start stands in.  Attached to vehicles that already fly
the window, a UTC clock is the plan's and a boot-time clock counts from the window's start.
"""

from __future__ import annotations

UTC, BOOT = "utc", "boot"
DAY_NS = 86_400 * 1_000_000_000
SLACK_NS = 120 * 1_000_000_000  # a UTC clock this far past the window's start (its GPS lock) still counts
FRESH_BOOT_MS = 600_000  # a boot-time clock this young (simulated ms) was started for the window


class VehicleClocks:
    """Plan time (ns) of the messages of ``n`` vehicles; ``start_s``: the window's start (simulated s
    since 00:00 of the plan's day), the plan time of each vehicle's first contact; ``latest_s``: the
    latest a UTC clock on the plan's day may be and still be taken as it is."""

    def __init__(
        self,
        epoch_ns: int,
        n: int,
        start_s: float = 0.0,
        attached: bool = False,
        latest_s: float | None = None,
    ):
        self.epoch_ns = epoch_ns  # 00:00 UTC of the plan's day
        self.start_ns = epoch_ns + round(start_s * 1e9)
        # a UTC clock on the plan's day up to this late still leaves the window its time: taken as it is
        latest = start_s if latest_s is None else max(start_s, latest_s)
        self.latest_ns = epoch_ns + round(latest * 1e9) + SLACK_NS
        self.attached = attached
        self.mode: list[str | None] = [None] * n  # UTC | BOOT, once the vehicle's autopilot is known
        self.offset: list[int | None] = [None] * n  # plan ns at time_boot_ms = 0
        self.shift_ns = [0] * n  # UTC vehicles: their UTC minus the plan's
        self.boot_ms = [0] * n  # latest time_boot_ms
        self.last = [self.start_ns] * n

    def set_mode(self, i: int, mode: str) -> None:
        """Vehicle ``i``'s simulated clock is its UTC (:data:`UTC`) or its boot time (:data:`BOOT`)."""
        self.mode[i] = mode

    def system_time(self, i: int, unix_usec: int, boot_ms: int) -> None:
        if unix_usec <= 0 or self.mode[i] != UTC:
            return  # no GPS time yet (ArduCopter before its first fix), or not its simulated clock
        utc = int(unix_usec) * 1000
        if self.offset[i] is None:
            # a clock already on the plan's day, not past the window's start, flies the plan by itself
            on_day = self.start_ns - DAY_NS <= utc <= self.latest_ns
            shift = 0 if self.attached or on_day else utc - self.start_ns
            self.shift_ns[i] = round(shift / 1e9) * 1_000_000_000  # whole seconds: waits by the second
        off = utc - int(boot_ms) * 1_000_000 - self.shift_ns[i]
        off -= off % 1_000_000  # whole ms: the twin's time_boot_ms is truncated to the ms
        cur = self.offset[i]
        if cur is None or abs(off - cur) > 1_000_000_000:  # first, or the vehicle rebooted / jumped
            self.offset[i] = off
            self.last[i] = max(self.last[i], off + self.boot_ms[i] * 1_000_000)

    def stamp(self, i: int, boot_ms: int | None) -> int:
        if boot_ms is not None:
            self.boot_ms[i] = boot_ms
            if self.offset[i] is None and self.mode[i] == BOOT:
                # booted for this window (or attached to one): boot 0 is the window's start; else now is
                fresh = self.attached or boot_ms <= FRESH_BOOT_MS
                self.offset[i] = self.start_ns - (0 if fresh else boot_ms * 1_000_000)
        off = self.offset[i]
        if boot_ms is not None and off is not None:
            t = off + boot_ms * 1_000_000
            if t > self.last[i]:
                self.last[i] = t
            return t
        return self.last[i]

    def based(self, i: int) -> bool:
        """Is vehicle ``i``'s time base known (its messages stamped exactly)?"""
        return self.offset[i] is not None

    def plan_s(self, i: int) -> float:
        """Vehicle ``i``'s latest time, simulated s since 00:00 of the plan's day."""
        return (self.last[i] - self.epoch_ns) / 1e9

    def now_ns(self) -> int:
        """The run's time: the slowest vehicle's latest time."""
        return min(self.last)
