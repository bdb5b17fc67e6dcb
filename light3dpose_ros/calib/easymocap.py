"""EasyMocap / ZJU-MoCap calibration: `intri.yml` + `extri.yml` (OpenCV FileStorage).

intri: `names` (list), `K_<cam>` 3x3, `dist_<cam>` (or `D_<cam>`) 1x5 k1 k2 p1 p2 k3, optional
`H_<cam>` / `W_<cam>` (image size; without them 2 * (cx, cy)). extri: `R_<cam>` Rodrigues 3x1
(used first, as EasyMocap does) or `Rot_<cam>` 3x3, `T_<cam>` 3x1 metres; X_cam = R X + T. The
pair is given as their directory or as either file (the other one is looked for beside it)."""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any, Literal, overload

import numpy as np

from ..geometry import Camera
from .rig import Calibration, CalibrationError
from .validate import build_camera
from .world import rotation_matrix


def is_filestorage(path: Path) -> bool:
    """OpenCV FileStorage YAML (EasyMocap's intri/extri.yml) starts with '%YAML:1.0'."""
    try:
        with path.open("rb") as f:
            return f.read(6) == b"%YAML:"
    except OSError:
        return False


def _easymocap_paths(path: Path) -> tuple[Path, Path]:
    if path.is_dir():
        intri, extri = path / "intri.yml", path / "extri.yml"
    elif path.name.startswith("intri"):
        intri, extri = path, path.with_name(path.name.replace("intri", "extri", 1))
    elif path.name.startswith("extri"):
        intri, extri = path.with_name(path.name.replace("extri", "intri", 1)), path
    else:
        raise CalibrationError(
            f"{path}: an OpenCV FileStorage file that is neither intri.yml "
            "nor extri.yml (EasyMocap's pair is read from their directory or "
            "either file)"
        )
    for p in (intri, extri):
        if not p.is_file():
            raise CalibrationError(
                f"{p}: not found (EasyMocap calibration needs intri.yml and extri.yml side by side)"
            )
    return intri, extri


def _fs_open(path: Path) -> Any:
    import cv2

    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # SystemError: OpenCV's parser on damaged text
        raise CalibrationError(
            f"{path}: not a readable OpenCV FileStorage file: {str(exc).strip().splitlines()[-1]}"
        ) from exc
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
def _fs_mat(
    fs: Any, path: Path, name: str, keys: Sequence[str], required: Literal[True] = True
) -> np.ndarray: ...
@overload
def _fs_mat(fs: Any, path: Path, name: str, keys: Sequence[str], required: bool) -> np.ndarray | None: ...
def _fs_mat(fs: Any, path: Path, name: str, keys: Sequence[str], required: bool = True) -> np.ndarray | None:
    for key in keys:
        node = fs.getNode(key)
        if not node.empty():
            mat = node.mat()
            if mat is None:
                raise CalibrationError(f"{path}: camera {name!r}: key {key!r}: expected an !!opencv-matrix")
            return np.asarray(mat, dtype=np.float64)
    if required:
        raise CalibrationError(f"{path}: camera {name!r}: missing key {' or '.join(repr(k) for k in keys)}")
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
        raise CalibrationError(
            f"{path}: damaged OpenCV FileStorage file: {str(exc).strip().splitlines()[-1][:160]}"
        ) from exc


def _load_easymocap(path: Path) -> Calibration:
    intri_p, extri_p = _easymocap_paths(Path(path))
    intri, extri = _fs_open(intri_p), _fs_open(extri_p)
    cams: dict[str, Camera] = {}
    extri_names = set(_fs_names(extri, extri_p))
    for name in _fs_names(intri, intri_p):
        if name in cams:
            raise CalibrationError(
                f"{intri_p}: camera {name!r}: key 'names': listed twice; names must be unique"
            )
        if name not in extri_names:
            raise CalibrationError(
                f"{extri_p}: camera {name!r} (listed in {intri_p.name}) is not in its 'names'"
            )
        K = _fs_mat(intri, intri_p, name, [f"K_{name}"])
        dist = _fs_mat(intri, intri_p, name, [f"dist_{name}", f"D_{name}"])
        rvec = _fs_mat(extri, extri_p, name, [f"R_{name}"], required=False)
        R = (
            rotation_matrix(rvec, f"camera {name!r}: R_{name}")
            if rvec is not None
            else _fs_mat(extri, extri_p, name, [f"R_{name}", f"Rot_{name}"])
        )
        T = _fs_mat(extri, extri_p, name, [f"T_{name}"])
        width = _fs_int(intri, f"W_{name}")
        height = _fs_int(intri, f"H_{name}")
        if width is None or height is None or width <= 0 or height <= 0:
            width, height = int(round(2 * K[0, 2])), int(round(2 * K[1, 2]))
        d = dist.ravel()
        if d.size not in (4, 5):
            raise CalibrationError(
                f"{intri_p}: camera {name!r}: key 'dist_{name}': expected 4 "
                f"or 5 coefficients (k1 k2 p1 p2 k3), got {d.size}"
            )
        cams[name] = build_camera(intri_p, name, partial(Camera, name, K, d, R, T.ravel(), width, height))
    return Calibration(cams, None, source=str(path))
