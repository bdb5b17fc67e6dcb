"""Pose2Sim / anipose / caliscope `Calib.toml`: one table per camera (`[cam_1]`, `[cam_0]`, or
the camera's name) with `name`, `size` [w, h], `matrix` 3x3, `distortions` [k1 k2 p1 p2 (k3)],
`rotation` Rodrigues [rx ry rz] (a 3x3 matrix is accepted too), `translation` [tx ty tz],
optional `fisheye`; `[metadata]` is skipped. X_cam = R X + T. Pose2Sim and caliscope write
metres; anipose writes the unit of its board's square length (often mm): `units` scales."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from ..geometry import Camera
from .rig import Calibration, CalibrationError
from .validate import build_camera
from .world import UNITS, rotation_matrix


def load_calib_toml(path: Path, units: str = "m") -> Calibration:
    """Calib.toml of Pose2Sim / anipose / caliscope; translations scaled from `units`."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: not valid TOML: {exc}") from exc
    scale = UNITS[units]
    cams: dict[str, Camera] = {}
    for section, entry in data.items():
        if section == "metadata" or not isinstance(entry, dict):
            continue
        name = str(entry.get("name", section))
        where = f"{path}: camera {name!r} (table [{section}])"
        if name in cams:
            raise CalibrationError(f"{where}: key 'name': a second camera of that name; names must be unique")
        for key in ("size", "matrix", "distortions", "rotation", "translation"):
            if key not in entry:
                raise CalibrationError(f"{where}: missing key {key!r}")
        if entry.get("fisheye", False):
            raise CalibrationError(
                f"{where}: key 'fisheye' is true: only the OpenCV pinhole model (k1 k2 p1 p2 k3) is supported"
            )
        size = entry["size"]
        if not isinstance(size, list) or len(size) != 2:
            raise CalibrationError(f"{where}: key 'size': expected [width, height], got {size!r}")
        dist = np.asarray(entry["distortions"], dtype=np.float64).ravel()
        if dist.size not in (4, 5):
            raise CalibrationError(
                f"{where}: key 'distortions': expected 4 or 5 coefficients (k1 k2 p1 p2 k3), got {dist.size}"
            )

        def build(e: dict = entry, n: str = name, d: np.ndarray = dist, s: list = size) -> Camera:
            R = rotation_matrix(e["rotation"], f"camera {n!r}: key 'rotation'")
            t = np.asarray(e["translation"], dtype=np.float64).ravel() * scale
            return Camera(n, np.asarray(e["matrix"], dtype=np.float64), d, R, t, s[0], s[1])

        cams[name] = build_camera(path, name, build)
    if not cams:
        raise CalibrationError(
            f"{path}: no camera tables (expected [cam_N] tables with name, "
            "size, matrix, distortions, rotation, translation)"
        )
    return Calibration(cams, None, source=str(path))
