"""The values of the nodes' /diagnostics message: what one period accumulates and what it gives."""

from __future__ import annotations

import time
from dataclasses import dataclass, field


@dataclass
class Period:
    """What happened since the last diagnostics message."""

    sets: int = 0
    latency_sum: float = 0.0
    latency_max: float = 0.0
    infer_sum: float = 0.0
    stage_sum: dict[str, float] = field(default_factory=dict)
    start: float = field(default_factory=time.monotonic)


@dataclass(frozen=True)
class Diagnostics:
    """The values of one /diagnostics status, and whether it is a warning."""

    values: dict[str, str]
    warn: bool
    message: str
