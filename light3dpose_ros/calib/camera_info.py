"""ROS `camera_calibration` / camera_info YAML (`image_width`, `image_height`, `camera_matrix`,
`distortion_model`, `distortion_coefficients`): one camera's intrinsics, no pose. Our YAML
refers to it per camera with `camera_info_file:` and keeps R, t itself."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from ..geometry import CameraError, plumb_bob_intrinsics
from ..textfiles import load_yaml_unique, yaml_error_line
from .rig import CalibrationError


def _ros_matrix(data: dict, key: str, n: int, path: Path) -> list[float]:
    entry = data.get(key)
    values = entry.get("data") if isinstance(entry, dict) else None
    if not isinstance(values, list) or len(values) != n:
        raise CalibrationError(
            f"{path}: key '{key}': expected a mapping with 'data' of {n} "
            f"numbers (rows, cols, data), got {entry!r}"
        )
    return values


def load_camera_info_yaml(path: Path, camera: str) -> dict[str, Any]:
    """One ROS camera_calibration YAML -> {width, height, K, dist} for camera `camera`."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: camera {camera!r}: camera_info file not found")
    try:
        data = load_yaml_unique(path.read_text())
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{path}: not valid YAML: {yaml_error_line(exc)}") from exc
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: expected a ROS camera_calibration mapping")
    for key in ("image_width", "image_height"):
        if not isinstance(data.get(key), int) or data[key] <= 0:
            raise CalibrationError(f"{path}: key {key!r}: expected a positive integer, got {data.get(key)!r}")
    dist_entry = data.get("distortion_coefficients", {"data": [0.0] * 5})
    dist = dist_entry.get("data") if isinstance(dist_entry, dict) else None
    if not isinstance(dist, list):
        raise CalibrationError(
            f"{path}: key 'distortion_coefficients': expected 'data' with 5 "
            f"numbers (k1 k2 p1 p2 k3), got {dist_entry!r}"
        )
    try:
        K, dist = plumb_bob_intrinsics(
            str(data.get("distortion_model", "plumb_bob")), dist, _ros_matrix(data, "camera_matrix", 9, path)
        )
    except CameraError as exc:
        raise CalibrationError(f"{path}: {exc}") from exc
    return {
        "width": data["image_width"],
        "height": data["image_height"],
        "K": K.ravel().tolist(),
        "dist": dist.tolist(),
    }


def is_camera_info_yaml(data: Any) -> bool:
    """True for the parsed text of a ROS camera_calibration YAML."""
    return isinstance(data, dict) and "camera_matrix" in data and "image_width" in data
