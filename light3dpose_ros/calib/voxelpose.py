"""VoxelPose-style calibration JSON (Shelf / Campus in mmpose and Faster-VoxelPose): camera id ->
R, T (camera centre in mm, x_cam = R @ (X - T)), fx fy cx cy, k = [k1 k2 k3], p = [p1 p2]."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..geometry import Camera, CameraError, as_matrix
from .rig import Calibration
from .validate import build_camera


def is_voxelpose(data: object) -> bool:
    """True for parsed JSON shaped as a VoxelPose calibration (camera id -> {fx, ...})."""
    return (
        isinstance(data, dict)
        and bool(data)
        and all(isinstance(v, dict) and "fx" in v for v in data.values())
    )


def calibration_from_voxelpose(data: dict, path: Path) -> Calibration:
    """A parsed VoxelPose calibration -> Calibration in our world (metres)."""
    cams: dict[str, Camera] = {}
    for name, e in data.items():
        name = str(name)

        def build(e: dict = e, n: str = name) -> Camera:
            R = as_matrix(e["R"], (3, 3), f"camera {n!r}: R")
            T = as_matrix(e["T"], (3,), f"camera {n!r}: T") / 1000.0
            k = np.asarray(e["k"], dtype=float).ravel()
            p = np.asarray(e["p"], dtype=float).ravel()
            if k.size != 3 or p.size != 2:
                raise CameraError(f"camera {n!r}: expected k = [k1, k2, k3] and p = [p1, p2]")
            K = as_matrix(
                [[e["fx"], 0, e["cx"]], [0, e["fy"], e["cy"]], [0, 0, 1]], (3, 3), f"camera {n!r}: K"
            )
            # The format carries no image size; without width/height keys use 2 * (cx, cy).
            width = e.get("width", int(round(2 * e["cx"])))
            height = e.get("height", int(round(2 * e["cy"])))
            return Camera(n, K, np.array([k[0], k[1], p[0], p[1], k[2]]), R, -R @ T, width, height)

        cams[name] = build_camera(path, name, build)
    return Calibration(cams, None, source=str(path))
