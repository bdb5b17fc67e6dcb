"""The tracker's timeout kept above the gap between processed sets (track_timeout 0: auto)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any


class TrackerTimeout:
    """track_timeout 0 (auto): keep the tracker's timeout above 3x the stamp gap between
    processed sets (a slow CPU processes one set in several), so that tracks survive from one
    result to the next and can be confirmed. Gives the tracker its own config copy (the
    Estimator's config is not written). `fixed`: a timeout given by the user, left alone."""

    def __init__(self, tracker: Any, fixed: bool, log: Callable[[str], Any]) -> None:
        self.tracker, self.fixed, self.log = tracker, fixed, log
        self.base = tracker.cfg.max_missed_seconds if tracker is not None else 0.0
        self.last: int | None = None  # stamp of the last processed set
        self.gap: float | None = None  # smoothed stamp gap between processed sets

    def update(self, stamp_ns: int) -> None:
        """Before the tracker sees the set at `stamp_ns`."""
        last, self.last = self.last, stamp_ns
        tracker = self.tracker
        if tracker is None or self.fixed or last is None or stamp_ns <= last:
            return
        gap = (stamp_ns - last) * 1e-9
        self.gap = gap if self.gap is None else 0.8 * self.gap + 0.2 * gap
        timeout = max(self.base, 3.0 * self.gap)
        if timeout > 1.2 * tracker.cfg.max_missed_seconds:
            self.log(
                f"results come every {self.gap:.2f} s: tracker timeout raised to "
                f"{timeout:.1f} s (parameter track_timeout fixes it)"
            )
        tracker.cfg = replace(tracker.cfg, max_missed_seconds=timeout)
