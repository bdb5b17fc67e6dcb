"""`load_calibration`: any calibration file (or EasyMocap's directory) -> a Calibration in world
metres, z up, the reader picked by the file's name and content."""

from __future__ import annotations

from pathlib import Path

import yaml

from ..textfiles import load_json_unique, load_yaml_unique, yaml_error_line
from .camera_info import is_camera_info_yaml
from .easymocap import is_filestorage, load_easymocap
from .ours import calibration_from_ours
from .panoptic import calibration_from_panoptic
from .rig import Calibration, CalibrationError
from .toml import load_calib_toml
from .validate import check_centres
from .voxelpose import calibration_from_voxelpose, is_voxelpose
from .world import UNITS, check_world, parse_up, rotate_world, scale_world, up_rotation


def load_calibration(path: str | Path, units: str | None = None, up: str | None = None) -> Calibration:
    """Read a calibration (a file, or EasyMocap's directory) into world metres, z up; see
    `_load`. Every failure is a CalibrationError naming the file (no camera, a duplicate camera
    name, text that is not UTF-8, a number no float holds)."""
    try:
        calib = _load(Path(path), units, up)
    except UnicodeDecodeError as exc:
        raise CalibrationError(
            f"{path}: not UTF-8 text (byte {exc.start}: {exc.object[exc.start : exc.start + 1]!r})"
        ) from exc
    except OverflowError as exc:
        raise CalibrationError(f"{path}: a number too large for a float64 ({exc})") from exc
    except (OSError, RecursionError, MemoryError) as exc:
        raise CalibrationError(f"{path}: cannot read: {type(exc).__name__}: {exc}") from exc
    if not calib.cameras:
        raise CalibrationError(f"{path}: no cameras (key 'cameras' is empty)")
    check_centres(calib, path)
    return calib


def _load(path: Path, units: str | None, up: str | None) -> Calibration:
    """The reader of `path`. `units` (m, cm, mm) and `up` (the file's up direction,
    world.parse_up) convert the files of other tools (EasyMocap, Calib.toml); without `up`
    their world must already be z up."""
    if path.is_dir() or path.suffix.lower() == ".toml" or is_filestorage(path):
        calib = (
            load_calib_toml(path, units or "m")
            if path.suffix.lower() == ".toml"
            else scale_world(load_easymocap(path), UNITS[units or "m"])
        )
        if up is not None:
            try:
                calib = rotate_world(calib, up_rotation(parse_up(up)))
            except ValueError as exc:
                raise CalibrationError(f"{path}: {exc}") from exc
        else:
            check_world(calib, path)
        return calib
    if units is not None or up is not None:
        raise CalibrationError(
            f"{path}: --units / --up apply to the files of other tools "
            "(EasyMocap intri/extri.yml, Calib.toml); this format has "
            "fixed units and axes"
        )
    if not path.is_file():
        raise CalibrationError(f"{path}: calibration file not found")
    text = path.read_bytes().decode("utf-8")
    if path.suffix.lower() in (".yaml", ".yml"):
        try:
            data = load_yaml_unique(text)
        except yaml.YAMLError as exc:
            raise CalibrationError(f"{path}: not valid YAML: {yaml_error_line(exc)}") from exc
        if is_camera_info_yaml(data):
            raise CalibrationError(
                f"{path}: a ROS camera_calibration file (one camera's intrinsics, no pose): "
                "refer to it from a calibration YAML of ours, per camera "
                "`camera_info_file: <this file>` beside R and t"
            )
        return calibration_from_ours(data, path)
    try:
        data = load_json_unique(text)
    except ValueError as exc:  # JSONDecodeError, a duplicate key
        raise CalibrationError(f"{path}: not valid JSON: {exc}") from exc
    if isinstance(data, dict) and isinstance(data.get("cameras"), list):
        return calibration_from_panoptic(data, path)
    if isinstance(data, dict) and isinstance(data.get("cameras"), dict):
        return calibration_from_ours(data, path)
    if is_voxelpose(data):
        return calibration_from_voxelpose(data, path)
    raise CalibrationError(
        f"{path}: unknown calibration format: expected our schema "
        "(top-level 'cameras' mapping), Panoptic ('cameras' list) or "
        "VoxelPose (camera id -> {R, T, fx, fy, cx, cy, k, p})"
    )
