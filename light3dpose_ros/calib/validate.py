"""The one check of every camera read from a calibration file, whatever its format.

`build_camera` builds a reader's Camera (whose own checks hold the physical bounds: image side,
focal length, distortion, principal point) and turns any failure into a CalibrationError that
names the file, the camera and the key; `check_centres` adds the bound that needs the world in
metres (a camera centre within MAX_WORLD_M of the origin), once a reader has converted units."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..geometry import Camera, CameraError
from .rig import Calibration, CalibrationError

MAX_WORLD_M = 10_000.0
"""A camera centre this far from the world origin (metres): the file is in another unit."""


def build_camera(path: str | Path, name: str, build: Callable[[], Camera]) -> Camera:
    """`build()`, its errors as CalibrationError naming `path` and camera `name` (a missing key
    of the reader's entry, a value of the wrong kind, a camera outside the physical bounds)."""
    try:
        return build()
    except CalibrationError:
        raise
    except CameraError as exc:
        raise CalibrationError(f"{path}: {exc}") from exc
    except KeyError as exc:
        raise CalibrationError(f"{path}: camera {name!r}: missing key {exc.args[0]!r}") from exc
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{path}: camera {name!r}: {exc}") from exc


def check_centres(calib: Calibration, path: str | Path) -> None:
    """Every camera centre within MAX_WORLD_M of the world origin (the world in metres)."""
    for name, cam in calib.cameras.items():
        distance = float(np.linalg.norm(cam.center))
        if not distance <= MAX_WORLD_M:
            raise CalibrationError(
                f"{path}: camera {name!r}: key 't': the camera centre is "
                f"{distance:.3g} m from the world origin; expected within "
                f"{MAX_WORLD_M:.0f} m (translations in another unit?)"
            )
