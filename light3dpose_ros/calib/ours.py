"""Our calibration schema (YAML, or the same mapping as JSON; see README "Calibration files"):
`cameras` (name -> width, height, K, dist, R, t, optional image_topic, camera_info_topic, or
camera_info_file for the intrinsics of a ROS camera_calibration YAML) and optional `space`."""

from __future__ import annotations

from collections.abc import Mapping
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..geometry import Camera, numbers_only
from .camera_info import load_camera_info_yaml
from .rig import Calibration, CalibrationError, Space
from .validate import build_camera

CAMERA_KEYS = {
    "width",
    "height",
    "K",
    "dist",
    "R",
    "t",
    "image_topic",
    "camera_info_topic",
    "camera_info_file",
}
REQUIRED = ("width", "height", "K", "R", "t")
INTRINSIC_KEYS = ("width", "height", "K", "dist")


def calibration_from_ours(data: Any, path: Path) -> Calibration:
    """Our schema, parsed from YAML or JSON text, -> Calibration (errors name file and key)."""
    if not isinstance(data, dict) or not isinstance(data.get("cameras"), dict):
        raise CalibrationError(f"{path}: missing key 'cameras' (a mapping of camera name -> parameters)")
    unknown_top = set(data) - {"cameras", "space"}
    if unknown_top:
        raise CalibrationError(
            f"{path}: unknown top-level key(s) {sorted(unknown_top)}; expected 'cameras' and optional 'space'"
        )
    cams: dict[str, Camera] = {}
    image_topics: dict[str, str] = {}
    info_topics: dict[str, str] = {}
    for name, entry in data["cameras"].items():
        name = str(name)
        if not isinstance(entry, dict):
            raise CalibrationError(f"{path}: camera {name!r}: expected a mapping, got {entry!r}")
        unknown = set(entry) - CAMERA_KEYS
        if unknown:
            raise CalibrationError(
                f"{path}: camera {name!r}: unknown key(s) {sorted(unknown)}; expected {sorted(CAMERA_KEYS)}"
            )
        if "camera_info_file" in entry:
            entry = _with_camera_info(entry, name, path)
        for key in REQUIRED:
            if key not in entry:
                raise CalibrationError(f"{path}: camera {name!r}: missing key {key!r}")
        for key, n in (("K", 9), ("R", 9), ("t", 3), ("dist", 5)):
            if key in entry and (
                not isinstance(entry[key], list) or len(entry[key]) != n or not numbers_only(entry[key])
            ):
                raise CalibrationError(
                    f"{path}: camera {name!r}: key {key!r}: expected a list "
                    f"of {n} numbers, got {entry[key]!r}"
                )
        cams[name] = build_camera(path, name, partial(camera_from_mapping, name, entry))
        for key, table in (("image_topic", image_topics), ("camera_info_topic", info_topics)):
            if key in entry:
                if not isinstance(entry[key], str):
                    raise CalibrationError(
                        f"{path}: camera {name!r}: key {key!r}: expected a string, got {entry[key]!r}"
                    )
                table[name] = entry[key]
    return Calibration(cams, _space(data.get("space"), path), image_topics, info_topics, str(path))


def _with_camera_info(entry: dict, name: str, path: Path) -> dict:
    """A camera entry whose intrinsics come from a ROS camera_calibration YAML."""
    ref = entry["camera_info_file"]
    if not isinstance(ref, str) or not ref:
        raise CalibrationError(
            f"{path}: camera {name!r}: key 'camera_info_file': expected a file name, got {ref!r}"
        )
    both = [k for k in INTRINSIC_KEYS if k in entry]
    if both:
        raise CalibrationError(
            f"{path}: camera {name!r}: keys {both} and 'camera_info_file' both give intrinsics; keep one"
        )
    info_path = Path(ref) if Path(ref).is_absolute() else path.parent / ref
    out = {k: v for k, v in entry.items() if k != "camera_info_file"}
    out.update(load_camera_info_yaml(info_path, name))
    return out


def _space(entry: Any, path: Path) -> Space | None:
    if entry is None:
        return None
    if not isinstance(entry, dict) or set(entry) != {"center", "size"}:
        raise CalibrationError(
            f"{path}: key 'space': expected a mapping with 'center' and "
            f"'size' (3 numbers each, metres), got {entry!r}"
        )
    for key in ("center", "size"):
        v = entry[key]
        if not isinstance(v, list) or len(v) != 3 or not numbers_only(v):
            raise CalibrationError(f"{path}: key 'space.{key}': expected 3 numbers, got {v!r}")
    center, size = (tuple(float(x) for x in entry[key]) for key in ("center", "size"))
    try:
        return Space(center, size)  # type: ignore[arg-type]
    except ValueError as exc:
        raise CalibrationError(f"{path}: key 'space': {exc}") from exc


def camera_from_mapping(name: str, entry: Mapping[str, Any]) -> Camera:
    """A Camera from one entry of our schema (also for tests and tools that build rigs in code)."""
    return Camera(
        name,
        np.asarray(entry["K"], float),
        np.asarray(entry.get("dist", [0] * 5), float),
        np.asarray(entry["R"], float),
        np.asarray(entry["t"], float),
        entry["width"],
        entry["height"],
    )


def calibration_to_dict(calib: Calibration) -> dict:
    """Our YAML schema as plain Python data."""
    cams: dict[str, dict] = {}
    for name, c in calib.cameras.items():
        entry: dict[str, Any] = {
            "width": c.width,
            "height": c.height,
            "K": [float(x) for x in c.K.ravel()],
            "dist": [float(x) for x in c.dist],
            "R": [float(x) for x in c.R.ravel()],
            "t": [float(x) for x in c.t],
        }
        if name in calib.image_topics:
            entry["image_topic"] = calib.image_topics[name]
        if name in calib.camera_info_topics:
            entry["camera_info_topic"] = calib.camera_info_topics[name]
        cams[name] = entry
    out: dict[str, Any] = {"cameras": cams}
    if calib.space is not None:
        out["space"] = {"center": list(calib.space.center), "size": list(calib.space.size)}
    return out


def save_calibration(calib: Calibration, path: str | Path) -> None:
    """Write our YAML schema (full float precision)."""
    from ..outfiles import write_text_atomic

    write_text_atomic(path, yaml.safe_dump(calibration_to_dict(calib), sort_keys=False))
