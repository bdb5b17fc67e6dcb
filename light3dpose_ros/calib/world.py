"""The world frame of other tools' calibrations: units, up direction, and the check that a
rig read from them is in metres, z up.

A world that is one camera's own frame (anipose's default: camera 0 at the origin, y down) or
in which the cameras' image-up directions do not point up on average is refused with the
command that converts it (`convert-calib --up AXIS`, which rotates the given axis of the file's
world onto +z). Translations implausible for metres (cameras more than MAX_RIG_M apart) are
refused with the `--units` to use."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..geometry import Camera, CameraError
from .rig import Calibration, CalibrationError

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
MAX_RIG_M = 100.0
"""Cameras further apart than this (metres) mean the file is in another unit."""
MIN_UP = 0.2
"""The cameras' mean image-up direction must have at least this z component (z up)."""
AXES = {
    "+x": (1, 0, 0),
    "-x": (-1, 0, 0),
    "+y": (0, 1, 0),
    "-y": (0, -1, 0),
    "+z": (0, 0, 1),
    "-z": (0, 0, -1),
}


def rotation_matrix(value: Any, what: str) -> np.ndarray:
    """Rodrigues vector (3 numbers) or 3x3 matrix -> 3x3 matrix."""
    import cv2

    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 3:
        return cv2.Rodrigues(arr.reshape(3, 1))[0]
    if arr.size == 9:
        return arr.reshape(3, 3)
    raise CameraError(
        f"{what}: expected a Rodrigues vector (3 numbers) or a 3x3 matrix, got shape {arr.shape}"
    )


def parse_up(text: str) -> np.ndarray:
    """`--up` value: an axis name (+x -x +y -y +z -z) or three numbers 'X,Y,Z' -> unit vector."""
    text = text.strip().lower()
    if text in AXES or f"+{text}" in AXES:
        vec = np.asarray(AXES.get(text, AXES.get(f"+{text}")), dtype=np.float64)
    else:
        try:
            vec = np.asarray([float(v) for v in text.split(",")], dtype=np.float64)
        except ValueError:
            vec = np.zeros(0)
        if vec.size != 3 or not np.all(np.isfinite(vec)) or np.linalg.norm(vec) < 1e-9:
            raise ValueError(
                f"--up: expected one of {', '.join(AXES)} or three numbers 'X,Y,Z', got {text!r}"
            )
    return vec / np.linalg.norm(vec)


def up_rotation(up: np.ndarray) -> np.ndarray:
    """Rotation A (3x3) with A @ up = +z: rows are the new x, y, z axes in the old frame."""
    z = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    seed = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = seed - z * (seed @ z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def rotate_world(calib: Calibration, A: np.ndarray) -> Calibration:
    """The same rig in the world X' = A X (so R' = R A^T, t unchanged)."""
    return calib.with_cameras(
        {n: Camera(c.name, c.K, c.dist, c.R @ A.T, c.t, c.width, c.height) for n, c in calib.cameras.items()}
    )


def scale_world(calib: Calibration, factor: float) -> Calibration:
    """The same rig with the world's lengths multiplied by `factor` (a unit change)."""
    return calib.with_cameras(
        {
            n: Camera(c.name, c.K, c.dist, c.R, c.t * factor, c.width, c.height)
            for n, c in calib.cameras.items()
        }
    )


def _nearest_axis(vec: np.ndarray) -> str:
    return max(AXES, key=lambda k: float(np.dot(AXES[k], vec)))


def check_world(calib: Calibration, path: Path) -> None:
    """Refuse a world frame that is not metres, z up (see the module docstring)."""
    cams = list(calib.cameras.values())
    centers = np.stack([c.center for c in cams])
    spread = float(np.max(np.linalg.norm(centers[:, None] - centers[None], axis=-1)))
    if spread > MAX_RIG_M:
        unit = "mm" if spread / 1000 >= 0.5 else "cm"  # the one giving a rig of >= 0.5 m
        raise CalibrationError(
            f"{path}: cameras are {spread:.0f} units apart: not metres (anipose writes its "
            f"board's unit, often mm); convert it with `light3dpose convert-calib {path} "
            f"--units {unit} -o rig.yaml` (or --units cm)"
        )
    ups = np.stack([-c.R[1] for c in cams])  # image-up (-y) direction in the world
    mean_up = ups.mean(axis=0)
    origin = [
        c.name for c in cams if np.allclose(c.R, np.eye(3), atol=1e-9) and np.allclose(c.t, 0, atol=1e-9)
    ]
    if origin or mean_up[2] < MIN_UP:
        why = (
            f"the world is camera {origin[0]!r}'s own frame (y down, as anipose writes it)"
            if origin
            else f"the cameras' image-up directions point along "
            f"{np.round(mean_up / max(np.linalg.norm(mean_up), 1e-12), 2).tolist()} on "
            f"average, not up (+z)"
        )
        raise CalibrationError(
            f"{path}: {why}: light3dpose needs a z-up world (metres), else the floor is "
            f"tilted. Convert it: `light3dpose convert-calib {path} --up "
            f"{_nearest_axis(mean_up)} -o rig.yaml` (--up names the direction of the file's "
            f"world that points up: an axis or 'X,Y,Z'; --up +z keeps a world that is z up)"
        )
