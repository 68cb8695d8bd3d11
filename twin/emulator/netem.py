"""Link impairment for the twin's MAVLink links, in the spirit of Linux ``netem``.

A :class:`LinkFaults` says what a link does to datagrams (loss, delay with jitter, duplication,
reordering); a :class:`ImpairedLink` applies it, seeded, to each datagram and keeps the
delayed ones in a due-time queue that the vehicle's event loop drains with :meth:`due`.
Times are wall-clock seconds (faults model the radio link, not the simulated day).

Spec strings, as on the command line: ``"loss=0.2,delay=50,jitter=10,duplicate=0.01,reorder=0.05"``
(probabilities in [0, 1], delay and jitter in milliseconds).
"""

from __future__ import annotations

import heapq
import random
from dataclasses import dataclass, field, fields

from uav_twin.twin.model.errors import UavTwinError


@dataclass(frozen=True)
class LinkFaults:
    loss: float = 0.0  # probability a datagram is dropped
    delay: float = 0.0  # one-way delay, ms
    jitter: float = 0.0  # uniform +- jitter on the delay, ms
    duplicate: float = 0.0  # probability a datagram is sent twice
    reorder: float = 0.0  # probability a datagram is held back by one extra delay slot (10 ms + delay)

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise UavTwinError(f"link fault {name}={v}: must be a probability in [0, 1]")
        for name in ("delay", "jitter"):
            v = getattr(self, name)
            if not 0.0 <= v <= 60_000.0:
                raise UavTwinError(f"link fault {name}={v}: must be milliseconds in [0, 60000]")

    @property
    def active(self) -> bool:
        return any(getattr(self, f.name) for f in fields(self))

    @classmethod
    def parse(cls, spec: str) -> LinkFaults:
        """Parse ``"loss=0.2,delay=50"``; raises UavTwinError naming the bad part."""
        known = {f.name for f in fields(cls)}
        kwargs: dict[str, float] = {}
        for part in filter(None, (p.strip() for p in spec.split(","))):
            key, sep, value = part.partition("=")
            if not sep or key not in known:
                raise UavTwinError(
                    f"link fault '{part}': expected NAME=VALUE with NAME in {', '.join(sorted(known))}"
                )
            try:
                kwargs[key] = float(value)
            except ValueError:
                raise UavTwinError(f"link fault '{part}': {value!r} is not a number") from None
        return cls(**kwargs)


@dataclass
class LinkStats:
    passed: int = 0
    dropped: int = 0
    duplicated: int = 0
    delayed: int = 0
    reordered: int = 0


@dataclass
class ImpairedLink:
    """Apply :class:`LinkFaults` to one direction of one link."""

    faults: LinkFaults
    seed: int = 0
    stats: LinkStats = field(default_factory=LinkStats)

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)
        self._queue: list[tuple[float, int, bytes]] = []
        self._seq = 0

    def submit(self, data: bytes, now: float) -> list[bytes]:
        """Offer a datagram at wall time ``now``; returns what goes out immediately."""
        f = self.faults
        rng = self._rng
        if f.loss and rng.random() < f.loss:
            self.stats.dropped += 1
            return []
        copies = 2 if f.duplicate and rng.random() < f.duplicate else 1
        if copies == 2:
            self.stats.duplicated += 1
        out = []
        for _ in range(copies):
            delay = f.delay / 1000.0
            if f.jitter:
                delay = max(0.0, delay + rng.uniform(-f.jitter, f.jitter) / 1000.0)
            if f.reorder and rng.random() < f.reorder:
                delay += 0.010 + f.delay / 1000.0
                self.stats.reordered += 1
            if delay <= 0.0:
                out.append(data)
                self.stats.passed += 1
            else:
                self._seq += 1
                heapq.heappush(self._queue, (now + delay, self._seq, data))
                self.stats.delayed += 1
        return out

    def due(self, now: float) -> list[bytes]:
        """Datagrams whose delay has run out by ``now``, in due order."""
        out = []
        q = self._queue
        while q and q[0][0] <= now:
            out.append(heapq.heappop(q)[2])
            self.stats.passed += 1
        return out

    def next_due(self) -> float | None:
        """Wall time of the next delayed datagram, or None."""
        return self._queue[0][0] if self._queue else None
