"""CMU Panoptic calibration JSON (`calibration_*.json`, `camera_parameters.json`).

Panoptic's world is centimetres, y down; it becomes ours by X_ours = A @ X_pan / 100 with
A = PANOPTIC_TO_WORLD (x stays, the Panoptic z becomes our y, the Panoptic "down" becomes our
"up"); so R_ours = R @ A.T, t_ours = t / 100."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..geometry import Camera, as_matrix
from .rig import Calibration, CalibrationError
from .validate import build_camera

PANOPTIC_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""Axis change from the Panoptic world (y down) to ours (z up); units change separately (cm->m)."""


def calibration_from_panoptic(data: dict, path: Path) -> Calibration:
    """A parsed Panoptic calibration (its 'cameras' list) -> Calibration in our world."""
    cams: dict[str, Camera] = {}
    for i, entry in enumerate(data["cameras"]):
        name = str(entry.get("name", i)) if isinstance(entry, dict) else str(i)

        if name in cams:
            raise CalibrationError(
                f"{path}: camera {name!r}: key 'name': a second camera of "
                f"that name (entry {i} of 'cameras'); names must be unique"
            )

        def build(e: dict = entry, n: str = name) -> Camera:
            R_pan = as_matrix(e["R"], (3, 3), f"camera {n!r}: R")
            t_pan = as_matrix(e["t"], (3,), f"camera {n!r}: t")
            width, height = e["resolution"]
            return Camera(n, e["K"], e["distCoef"], R_pan @ PANOPTIC_TO_WORLD.T, t_pan / 100.0, width, height)

        cams[name] = build_camera(path, name, build)
    return Calibration(cams, None, source=str(path))
