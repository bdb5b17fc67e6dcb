"""Calibration files of other tools, read into our cameras (world metres, z up, x_cam = R X + t).

- EasyMocap / ZJU-MoCap: `intri.yml` + `extri.yml` (OpenCV FileStorage). intri: `names` (list),
  `K_<cam>` 3x3, `dist_<cam>` (or `D_<cam>`) 1x5 k1 k2 p1 p2 k3, optional `H_<cam>` / `W_<cam>`
  (image size; without them 2 * (cx, cy)). extri: `R_<cam>` Rodrigues 3x1 (used first, as
  EasyMocap does) or `Rot_<cam>` 3x3, `T_<cam>` 3x1 metres; X_cam = R X + T. The pair is given as
  their directory or as either file (the other one is looked for beside it).
- Pose2Sim / anipose / caliscope `Calib.toml`: one table per camera (`[cam_1]`, `[cam_0]`, or
  the camera's name) with `name`, `size` [w, h], `matrix` 3x3, `distortions` [k1 k2 p1 p2 (k3)],
  `rotation` Rodrigues [rx ry rz] (a 3x3 matrix is accepted too), `translation` [tx ty tz],
  optional `fisheye`; `[metadata]` is skipped. X_cam = R X + T. Pose2Sim and caliscope write
  metres; anipose writes the unit of its board's square length (often mm): `units` scales.
- ROS `camera_calibration` / camera_info YAML (`image_width`, `image_height`, `camera_matrix`,
  `distortion_model`, `distortion_coefficients`): intrinsics only; our YAML refers to it per
  camera with `camera_info_file:` and keeps R, t itself.

Imported worlds are checked to be z up (a tilted or sideways world would give a tilted floor):
a world that is one camera's own frame (anipose's default: camera 0 at the origin, y down) or in
which the cameras' image-up directions do not point up on average is refused with the command
that converts it (`convert-calib --up AXIS`, which rotates the given axis of the file's world
onto +z). Translations implausible for metres (cameras more than MAX_RIG_M apart) are refused
with the `--units` to use.
"""
from __future__ import annotations

import tomllib
from functools import partial
from pathlib import Path
from collections.abc import Callable, Sequence
from typing import Any, Literal, overload

import numpy as np
import yaml

from .geometry import Calibration, CalibrationError, Camera, CameraError, plumb_bob_intrinsics

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
MAX_RIG_M = 100.0
"""Cameras further apart than this (metres) mean the file is in another unit."""
MIN_UP = 0.2
"""The cameras' mean image-up direction must have at least this z component (z up)."""
AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0),
        "+z": (0, 0, 1), "-z": (0, 0, -1)}


# --- shared -------------------------------------------------------------------------------------
def _camera(path: Path, name: str, build: Callable[[], Camera]) -> Camera:
    try:
        return build()
    except CameraError as exc:
        raise CalibrationError(f"{path}: {exc}") from exc


def _rotation(value: Any, what: str) -> np.ndarray:
    """Rodrigues vector (3 numbers) or 3x3 matrix -> 3x3 matrix."""
    import cv2
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 3:
        return cv2.Rodrigues(arr.reshape(3, 1))[0]
    if arr.size == 9:
        return arr.reshape(3, 3)
    raise CameraError(f"{what}: expected a Rodrigues vector (3 numbers) or a 3x3 matrix, got "
                      f"shape {arr.shape}")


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
            raise ValueError(f"--up: expected one of {', '.join(AXES)} or three numbers "
                             f"'X,Y,Z', got {text!r}")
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
    cams = {n: Camera(c.name, c.K, c.dist, c.R @ A.T, c.t, c.width, c.height)
            for n, c in calib.cameras.items()}
    return Calibration(cams, calib.space, calib.image_topics, calib.camera_info_topics,
                       calib.source)


def scale_world(calib: Calibration, factor: float) -> Calibration:
    cams = {n: Camera(c.name, c.K, c.dist, c.R, c.t * factor, c.width, c.height)
            for n, c in calib.cameras.items()}
    return Calibration(cams, calib.space, calib.image_topics, calib.camera_info_topics,
                       calib.source)


def _nearest_axis(vec: np.ndarray) -> str:
    return max(AXES, key=lambda k: float(np.dot(AXES[k], vec)))


def check_world(calib: Calibration, path: Path) -> None:
    """Refuse a world frame that is not metres, z up (see the module docstring)."""
    cams = list(calib.cameras.values())
    centers = np.stack([c.center for c in cams])
    spread = float(np.max(np.linalg.norm(centers[:, None] - centers[None], axis=-1)))
    if spread > MAX_RIG_M:
        unit = "mm" if spread / 1000 >= 0.5 else "cm"    # the one giving a rig of >= 0.5 m
        raise CalibrationError(
            f"{path}: cameras are {spread:.0f} units apart: not metres (anipose writes its "
            f"board's unit, often mm); convert it with `light3dpose convert-calib {path} "
            f"--units {unit} -o rig.yaml` (or --units cm)")
    ups = np.stack([-c.R[1] for c in cams])          # image-up (-y) direction in the world
    mean_up = ups.mean(axis=0)
    origin = [c.name for c in cams if np.allclose(c.R, np.eye(3), atol=1e-9)
              and np.allclose(c.t, 0, atol=1e-9)]
    if origin or mean_up[2] < MIN_UP:
        why = (f"the world is camera {origin[0]!r}'s own frame (y down, as anipose writes it)"
               if origin else f"the cameras' image-up directions point along "
               f"{np.round(mean_up / max(np.linalg.norm(mean_up), 1e-12), 2).tolist()} on "
               f"average, not up (+z)")
        raise CalibrationError(
            f"{path}: {why}: light3dpose needs a z-up world (metres), else the floor is "
            f"tilted. Convert it: `light3dpose convert-calib {path} --up "
            f"{_nearest_axis(mean_up)} -o rig.yaml` (--up names the direction of the file's "
            f"world that points up: an axis or 'X,Y,Z'; --up +z keeps a world that is z up)")


# --- EasyMocap ----------------------------------------------------------------------------------
def _easymocap_paths(path: Path) -> tuple[Path, Path]:
    if path.is_dir():
        intri, extri = path / "intri.yml", path / "extri.yml"
    elif path.name.startswith("intri"):
        intri, extri = path, path.with_name(path.name.replace("intri", "extri", 1))
    elif path.name.startswith("extri"):
        intri, extri = path.with_name(path.name.replace("extri", "intri", 1)), path
    else:
        raise CalibrationError(f"{path}: an OpenCV FileStorage file that is neither intri.yml "
                               "nor extri.yml (EasyMocap's pair is read from their directory or "
                               "either file)")
    for p in (intri, extri):
        if not p.is_file():
            raise CalibrationError(f"{p}: not found (EasyMocap calibration needs intri.yml and "
                                   "extri.yml side by side)")
    return intri, extri


def _fs_open(path: Path) -> Any:
    import cv2
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # SystemError: OpenCV's parser on damaged text
        raise CalibrationError(f"{path}: not a readable OpenCV FileStorage file: "
                               f"{str(exc).strip().splitlines()[-1]}") from exc
    if not fs.isOpened():
        raise CalibrationError(f"{path}: not a readable OpenCV FileStorage file")
    return fs


def _fs_names(fs: Any, path: Path) -> list[str]:
    node = fs.getNode("names")
    if node.empty() or not node.isSeq() or node.size() == 0:
        raise CalibrationError(f"{path}: missing key 'names' (the list of camera names)")
    names = []
    for i in range(node.size()):
        item = node.at(i)
        names.append(item.string() if item.isString() else str(int(item.real())))
    return names


@overload
def _fs_mat(fs: Any, path: Path, name: str, keys: Sequence[str],
            required: Literal[True] = True) -> np.ndarray: ...
@overload
def _fs_mat(fs: Any, path: Path, name: str, keys: Sequence[str],
            required: bool) -> np.ndarray | None: ...
def _fs_mat(fs: Any, path: Path, name: str, keys: Sequence[str], required: bool = True
            ) -> np.ndarray | None:
    for key in keys:
        node = fs.getNode(key)
        if not node.empty():
            mat = node.mat()
            if mat is None:
                raise CalibrationError(f"{path}: camera {name!r}: key {key!r}: expected an "
                                       "!!opencv-matrix")
            return np.asarray(mat, dtype=np.float64)
    if required:
        raise CalibrationError(f"{path}: camera {name!r}: missing key "
                               f"{' or '.join(repr(k) for k in keys)}")
    return None


def _fs_int(fs: Any, key: str) -> int | None:
    node = fs.getNode(key)
    return None if node.empty() else int(node.real())


def load_easymocap(path: Path) -> Calibration:
    """EasyMocap / ZJU-MoCap intri.yml + extri.yml (directory or either file), as written."""
    import cv2
    try:
        return _load_easymocap(path)
    except (cv2.error, SystemError) as exc:  # OpenCV on a damaged file: a node of a wrong kind
        raise CalibrationError(f"{path}: damaged OpenCV FileStorage file: "
                               f"{str(exc).strip().splitlines()[-1][:160]}") from exc


def _load_easymocap(path: Path) -> Calibration:
    intri_p, extri_p = _easymocap_paths(Path(path))
    intri, extri = _fs_open(intri_p), _fs_open(extri_p)
    cams: dict[str, Camera] = {}
    extri_names = set(_fs_names(extri, extri_p))
    for name in _fs_names(intri, intri_p):
        if name in cams:
            raise CalibrationError(f"{intri_p}: camera {name!r}: key 'names': listed twice; "
                                   "names must be unique")
        if name not in extri_names:
            raise CalibrationError(f"{extri_p}: camera {name!r} (listed in {intri_p.name}) is "
                                   "not in its 'names'")
        K = _fs_mat(intri, intri_p, name, [f"K_{name}"])
        dist = _fs_mat(intri, intri_p, name, [f"dist_{name}", f"D_{name}"])
        rvec = _fs_mat(extri, extri_p, name, [f"R_{name}"], required=False)
        R = _rotation(rvec, f"camera {name!r}: R_{name}") if rvec is not None else \
            _fs_mat(extri, extri_p, name, [f"R_{name}", f"Rot_{name}"])
        T = _fs_mat(extri, extri_p, name, [f"T_{name}"])
        assert K is not None and dist is not None and T is not None
        width = _fs_int(intri, f"W_{name}")
        height = _fs_int(intri, f"H_{name}")
        if width is None or height is None or width <= 0 or height <= 0:
            width, height = int(round(2 * K[0, 2])), int(round(2 * K[1, 2]))
        d = dist.ravel()
        if d.size not in (4, 5):
            raise CalibrationError(f"{intri_p}: camera {name!r}: key 'dist_{name}': expected 4 "
                                   f"or 5 coefficients (k1 k2 p1 p2 k3), got {d.size}")
        cams[name] = _camera(intri_p, name, partial(Camera, name, K, d, R, T.ravel(), width, height))
    calib = Calibration(cams, None, source=str(path))
    return calib


# --- Pose2Sim / anipose / caliscope -------------------------------------------------------------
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
            raise CalibrationError(f"{where}: key 'name': a second camera of that name; names "
                                   "must be unique")
        for key in ("size", "matrix", "distortions", "rotation", "translation"):
            if key not in entry:
                raise CalibrationError(f"{where}: missing key {key!r}")
        if entry.get("fisheye", False):
            raise CalibrationError(f"{where}: key 'fisheye' is true: only the OpenCV pinhole "
                                   "model (k1 k2 p1 p2 k3) is supported")
        size = entry["size"]
        if not isinstance(size, list) or len(size) != 2:
            raise CalibrationError(f"{where}: key 'size': expected [width, height], got {size!r}")
        dist = np.asarray(entry["distortions"], dtype=np.float64).ravel()
        if dist.size not in (4, 5):
            raise CalibrationError(f"{where}: key 'distortions': expected 4 or 5 coefficients "
                                   f"(k1 k2 p1 p2 k3), got {dist.size}")

        def build(e: dict = entry, n: str = name, d: np.ndarray = dist, s: list = size) -> Camera:
            R = _rotation(e["rotation"], f"camera {n!r}: key 'rotation'")
            t = np.asarray(e["translation"], dtype=np.float64).ravel() * scale
            return Camera(n, np.asarray(e["matrix"], dtype=np.float64), d, R, t, s[0], s[1])
        try:
            cams[name] = _camera(path, name, build)
        except (TypeError, ValueError) as exc:
            if isinstance(exc, CalibrationError):
                raise
            raise CalibrationError(f"{where}: {exc}") from exc
    if not cams:
        raise CalibrationError(f"{path}: no camera tables (expected [cam_N] tables with name, "
                               "size, matrix, distortions, rotation, translation)")
    return Calibration(cams, None, source=str(path))


# --- ROS camera_calibration YAML ----------------------------------------------------------------
def _ros_matrix(data: dict, key: str, n: int, path: Path) -> list[float]:
    entry = data.get(key)
    values = entry.get("data") if isinstance(entry, dict) else None
    if not isinstance(values, list) or len(values) != n:
        raise CalibrationError(f"{path}: key '{key}': expected a mapping with 'data' of {n} "
                               f"numbers (rows, cols, data), got {entry!r}")
    return values


def load_camera_info_yaml(path: Path, camera: str) -> dict[str, Any]:
    """One ROS camera_calibration YAML -> {width, height, K, dist} for camera `camera`."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: camera {camera!r}: camera_info file not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{path}: not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: expected a ROS camera_calibration mapping")
    for key in ("image_width", "image_height"):
        if not isinstance(data.get(key), int) or data[key] <= 0:
            raise CalibrationError(f"{path}: key {key!r}: expected a positive integer, got "
                                   f"{data.get(key)!r}")
    dist_entry = data.get("distortion_coefficients", {"data": [0.0] * 5})
    dist = dist_entry.get("data") if isinstance(dist_entry, dict) else None
    if not isinstance(dist, list):
        raise CalibrationError(f"{path}: key 'distortion_coefficients': expected 'data' with 5 "
                               f"numbers (k1 k2 p1 p2 k3), got {dist_entry!r}")
    try:
        K, dist = plumb_bob_intrinsics(str(data.get("distortion_model", "plumb_bob")), dist,
                                       _ros_matrix(data, "camera_matrix", 9, path))
    except CameraError as exc:
        raise CalibrationError(f"{path}: {exc}") from exc
    return {"width": data["image_width"], "height": data["image_height"],
            "K": K.ravel().tolist(), "dist": dist.tolist()}


def is_camera_info_yaml(data: Any) -> bool:
    return isinstance(data, dict) and "camera_matrix" in data and "image_width" in data

