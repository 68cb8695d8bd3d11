"""A non-blocking protocol exchange with one vehicle: a step, its timeout and retries.

The step timeout and the retries follow the link's measurements (:meth:`Link.step_timeout`,
:meth:`Link.step_retries`) unless the transaction fixes them; each step answered at its first try is
timed for the link."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from uav_twin.missions.gcs.link import Link


@dataclass
class Transaction:
    """Base of a non-blocking protocol exchange with one vehicle."""

    link: Link
    timeout_s: float | None = None  # None: the link's measured step timeout
    retries: int | None = None  # None: the link's (PROTOCOL_RETRIES, more on a link measured lossy)
    done: bool = False
    error: str | None = None
    #: the link's measured step timeout (False: the protocol's timeout_s, e.g. a command the vehicle
    #: may take a while to act on)
    adaptive_timeout = True
    _deadline: float = 0.0
    _tries: int = 0
    _sent_at: float = 0.0

    def step_timeout(self) -> float:
        """This step's timeout, s."""
        if self.timeout_s is not None:
            return self.timeout_s
        return self.link.step_timeout() if self.adaptive_timeout else self.link.timeout_s

    def max_retries(self) -> int:
        return self.retries if self.retries is not None else self.link.step_retries()

    def _arm(self) -> None:
        self._sent_at = time.monotonic()
        self._deadline = self._sent_at + self.step_timeout()

    def _answered(self, rearm: bool = True) -> None:
        """The vehicle answered the current step: time it (first tries only), and arm the next."""
        if not self._tries:
            self.link.measured(time.monotonic() - self._sent_at)
        else:  # a step lost and then answered: loss, where a step never answered may be an outage
            self.link.lost(self._tries)
        self._tries = 0
        if rearm:
            self._arm()

    def fail(self, why: str) -> None:
        self.done, self.error = True, why

    def tick(self, now: float) -> None:
        if self.done or now < self._deadline:
            return
        if self._tries >= self.max_retries():
            self.fail(self.timeout_reason())
            return
        self._tries += 1
        self.link.retried(
            f"{self.retry_stage()}: no answer in {self.step_timeout():.2g} s, "
            f"retry {self._tries}/{self.max_retries()}"
        )
        self.resend()
        self._arm()

    def retries_text(self) -> str:
        """``N retries of T s`` for a timeout reason."""
        return f"{self._tries} retries of {self.step_timeout():.2g} s"

    # subclasses
    def start(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def resend(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def on_message(self, msg: Any) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def timeout_reason(self) -> str:
        return "no answer"

    def retry_stage(self) -> str:
        return type(self).__name__.lower()


@dataclass
class Pause(Transaction):
    """Sends nothing: done ``timeout_s`` wall seconds after it starts (a backoff inside a job)."""

    def start(self) -> None:
        self._deadline = time.monotonic() + (self.timeout_s or 0.0)

    def tick(self, now: float) -> None:
        if now >= self._deadline:
            self.done = True

    def resend(self) -> None:
        pass

    def on_message(self, msg: Any) -> None:
        pass
