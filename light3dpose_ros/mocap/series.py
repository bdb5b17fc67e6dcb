"""The people of a run as time series: one row per synchronized set, one track per person id."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..layout import NUM_JOINTS
from ..types import Skeleton3D

UNITS = {"m": 1.0, "mm": 1000.0}
AXES = ("opensim", "world")
"""opensim: Y up, (X, Y, Z) = (y, z, x) of our z-up world: a rotation, never a mirror (swapping
y and z alone would put left markers on the right); world: our frame as it is (x, y, z; z up)."""


def person_id(person: Skeleton3D, index: int) -> int:
    """The track id, or the person's index in its set when untracked (the lift rule)."""
    return int(person.id) if person.id >= 0 else index


@dataclass
class People:
    """Every set's stamp and the joints of each person in it (world metres, NaN = missing)."""

    stamps_ns: list[int] = field(default_factory=list)
    rows: dict[int, dict[int, np.ndarray]] = field(default_factory=dict)  # id -> {row: (14, 3)}

    def add(self, stamp_ns: int, skeletons: Sequence[Skeleton3D]) -> None:
        row = len(self.stamps_ns)
        self.stamps_ns.append(int(stamp_ns))
        for i, person in enumerate(skeletons):
            self.rows.setdefault(person_id(person, i), {})[row] = np.array(person.joints)

    @property
    def ids(self) -> list[int]:
        return sorted(self.rows)

    def joints(self, pid: int) -> np.ndarray:
        """(sets, 14, 3) of one person, NaN where absent or missing."""
        out = np.full((len(self.stamps_ns), NUM_JOINTS, 3), np.nan)
        for row, j in self.rows.get(pid, {}).items():
            out[row] = j
        return out

    def rate(self, default: float = 30.0) -> float:
        """Sets per second: the median stamp gap (`default` with fewer than two sets)."""
        if len(self.stamps_ns) < 2:
            return default
        gaps = np.diff(np.asarray(self.stamps_ns, dtype=np.float64))
        gap = float(np.median(gaps[gaps > 0])) if np.any(gaps > 0) else 0.0
        return 1e9 / gap if gap > 0 else default


def convert(joints: np.ndarray, units: str, axes: str) -> np.ndarray:
    """(..., 3) world metres -> `units` on `axes` (see AXES)."""
    if units not in UNITS:
        raise ValueError(f"units {units!r}: expected one of {', '.join(UNITS)}")
    if axes not in AXES:
        raise ValueError(f"axes {axes!r}: expected one of {', '.join(AXES)}")
    out = np.asarray(joints, dtype=np.float64) * UNITS[units]
    return out[..., [1, 2, 0]] if axes == "opensim" else out
