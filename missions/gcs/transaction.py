"""A non-blocking protocol exchange with one vehicle: a step, its timeout and retries."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from uav_twin.missions.gcs.link import PROTOCOL_RETRIES, Link


@dataclass
class Transaction:
    """Base of a non-blocking protocol exchange with one vehicle."""

    link: Link
    timeout_s: float | None = None  # None: the link's (PROTOCOL_TIMEOUT_S unless set)
    retries: int = PROTOCOL_RETRIES
    done: bool = False
    error: str | None = None
    _deadline: float = 0.0
    _tries: int = 0

    def __post_init__(self) -> None:
        if self.timeout_s is None:
            self.timeout_s = self.link.timeout_s

    def _arm(self) -> None:
        self._deadline = time.monotonic() + self.timeout_s

    def fail(self, why: str) -> None:
        self.done, self.error = True, why

    def tick(self, now: float) -> None:
        if self.done or now < self._deadline:
            return
        if self._tries >= self.retries:
            self.fail(self.timeout_reason())
            return
        self._tries += 1
        self.link.retried(
            f"{self.retry_stage()}: no answer in {self.timeout_s:g} s, retry {self._tries}/{self.retries}"
        )
        self.resend()
        self._arm()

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
