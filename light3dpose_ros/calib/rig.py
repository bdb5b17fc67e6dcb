"""A calibrated rig: cameras by name, an optional detection space, optional ROS topics.

The detection space rule (`check_space_center`, `check_space_size`) is the one every reader of
a space uses: calibration files, the `--space-*` options and the voxel grid placement."""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from ..geometry import Camera

MAX_SPACE_SIZE = 1000.0
"""Metres per side of a detection space: larger is a units mistake (mm for m), not a rig."""


class CalibrationError(ValueError):
    """A calibration file that cannot be read; the message names the file, camera and key."""


def check_space_center(center: Sequence[Any], what: str = "space center") -> None:
    """ValueError unless `center` is 3 finite numbers (metres); the message starts with `what`."""
    if len(center) != 3 or not all(_is_number(c) and math.isfinite(c) for c in center):
        raise ValueError(f"{what}: expected 3 finite numbers (metres), got {list(center)}")


def check_space_size(size: Sequence[Any], what: str = "space size") -> None:
    """ValueError unless `size` is 3 numbers in (0, MAX_SPACE_SIZE] metres."""
    if len(size) != 3 or not all(_is_number(x) and 0 < x <= MAX_SPACE_SIZE for x in size):
        raise ValueError(f"{what}: expected 3 numbers in (0, {MAX_SPACE_SIZE:g}] metres, got {list(size)}")


def _is_number(x: Any) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


@dataclass(frozen=True)
class Space:
    """The detection space S: an axis-aligned box in world metres (checked on construction)."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]

    def __post_init__(self) -> None:
        check_space_center(self.center)
        check_space_size(self.size)


@dataclass
class Calibration:
    """Cameras by name, optional detection space and optional ROS topics per camera."""

    cameras: dict[str, Camera]
    space: Space | None = None
    image_topics: dict[str, str] = field(default_factory=dict)
    camera_info_topics: dict[str, str] = field(default_factory=dict)
    source: str = ""

    def subset(self, names: Sequence[str]) -> Calibration:
        missing = [n for n in names if n not in self.cameras]
        if missing:
            raise CalibrationError(
                f"{self.source}: cameras {missing} not in the calibration (it has {sorted(self.cameras)})"
            )
        return Calibration(
            {n: self.cameras[n] for n in names},
            self.space,
            {n: v for n, v in self.image_topics.items() if n in names},
            {n: v for n, v in self.camera_info_topics.items() if n in names},
            self.source,
        )

    def with_cameras(self, cameras: dict[str, Camera]) -> Calibration:
        """The same rig (space, topics, source) with other cameras."""
        return Calibration(cameras, self.space, self.image_topics, self.camera_info_topics, self.source)
