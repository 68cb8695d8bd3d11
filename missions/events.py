"""The run's events: every one logged to ``/events`` at the plan's time; warnings also kept for the
run's result and printed to stderr, each (UAV, kind) once (the log holds them all)."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import Any

from uav_twin.missions.clocks import VehicleClocks
from uav_twin.missions.mcaplog import McapLog
from uav_twin.missions.summary import LOG_INFO, LOG_WARN


class RunEvents:
    """Events of the run, on ``log`` at ``clock``'s time; ``warnings`` (the run's result) gets every
    warning's text; ``quiet``: print nothing."""

    def __init__(self, log: McapLog, clock: VehicleClocks, warnings: list[str], quiet: bool):
        self.log, self.clock = log, clock
        self.warnings = warnings
        self.quiet = quiet
        self._printed: set[tuple[str, str]] = set()
        self._bar: Any = None  # a progress bar printed around, while the day is flown

    def event(self, level: int, text: str, t_ns: int | None = None, kind: str = "") -> None:
        """Log an event (at ``t_ns``, else the run's time now); a warning also goes to stderr, the
        first of each (UAV, ``kind``) only."""
        t = self.clock.now_ns() if t_ns is None else t_ns
        self.log.event(level, text, t)
        if level >= LOG_WARN:
            self.warnings.append(text)
            key = (text.split(":", 1)[0], kind) if kind else None
            if not self.quiet and (key is None or key not in self._printed):
                if key is not None:
                    self._printed.add(key)
                    text += " (further ones of this UAV: see /events)"
                self._print(f"warning: {text}")

    def note(self, text: str, t_ns: int) -> None:
        """An information event in the log only."""
        self.log.event(LOG_INFO, text, t_ns)

    def statustext(self, i: int, d: dict[str, Any], t_ns: int) -> None:
        """A vehicle's STATUSTEXT: a warning from severity WARNING up, else information."""
        self.event(LOG_WARN if d["severity"] <= 4 else LOG_INFO, f"uav{i}: {d['text']}", t_ns)

    @contextlib.contextmanager
    def printing_through(self, bar: Any) -> Iterator[None]:
        """Print warnings through ``bar`` (a tqdm progress bar, or None) while it is shown."""
        self._bar = bar
        try:
            yield
        finally:
            self._bar = None

    def _print(self, text: str) -> None:
        if self._bar is not None:
            self._bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr)
