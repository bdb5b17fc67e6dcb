"""Throttled warnings: a kind of warning at most once per interval per key, with a count of
what was held back (the nodes, `bags/replay.py`, `standalone/video.py`)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

WARN_INTERVAL = 5.0  # seconds between two warnings of one kind (nodes' default, replay)


class Throttle:
    """At most one warning per key per `interval` seconds; counts what it held back."""

    def __init__(self, interval: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval, self.clock = interval, clock
        self._last: dict[Any, float] = {}
        self._held: dict[Any, int] = {}
        self._lock = threading.Lock()

    def __call__(self, key: Any) -> int | None:
        """None = stay quiet; else the number of occurrences held back since the last warning."""
        now = self.clock()
        with self._lock:
            last = self._last.get(key)
            if last is not None and now - last < self.interval:
                self._held[key] = self._held.get(key, 0) + 1
                return None
            self._last[key] = now
            return self._held.pop(key, 0)


class Warnings:
    """`warn(key, message)`: the message through `log`, throttled per key (see Throttle)."""

    def __init__(
        self, log: Callable[[str], Any], interval: float, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.log, self.throttle = log, Throttle(interval, clock)

    def __call__(self, key: Any, message: str) -> bool:
        """True if the message went out (`(N more since the last warning)` appended)."""
        held = self.throttle(key)
        if held is None:
            return False
        self.log(message + (f" ({held} more since the last warning)" if held else ""))
        return True
