"""Cameras and calibration files: one exact pinhole + OpenCV plumb_bob model, no ROS import.

World frame everywhere in light3dpose: metres, z up (REP-103). A camera maps a world point X to
camera coordinates x_cam = R @ X + t, then to pixels with K and the OpenCV distortion
(k1, k2, p1, p2, k3), exactly as `cv2.projectPoints` does.

Calibration formats read here (all converted to that world frame):
- ours (YAML, see README "Calibration files"),
- CMU Panoptic JSON (`calibration_*.json`, `camera_parameters.json`): centimetres, y down,
  converted by X_ours = A @ X_pan / 100 with A = [[1,0,0],[0,0,1],[0,-1,0]] (x stays, the
  Panoptic z becomes our y, the Panoptic "down" becomes our "up"); so R_ours = R @ A.T, t_ours = t/100,
- VoxelPose-style JSON (Shelf/Campus in mmpose / Faster-VoxelPose): per camera R, T (camera
  centre in mm, x_cam = R @ (X - T)), fx fy cx cy, k = [k1 k2 k3], p = [p1 p2],
- other tools' files (EasyMocap intri/extri.yml, Pose2Sim / anipose / caliscope Calib.toml, ROS
  camera_calibration YAML referenced from ours): calib_formats.py.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml
from numpy.typing import ArrayLike

try:  # torch is optional for the numpy half of this module
    import torch
except ImportError:  # pragma: no cover
    torch = None  # type: ignore[assignment]

PANOPTIC_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""Axis change from the Panoptic world (y down) to ours (z up); units change separately (cm->m)."""

SUPPORTED_DISTORTION_MODELS = ("plumb_bob", "rational_polynomial", "none", "")
"""CameraInfo distortion models read (any case); rational_polynomial only with k4..k6 = 0."""


class CameraError(ValueError):
    """Invalid camera parameters."""


def plumb_bob_intrinsics(distortion_model: str, d: ArrayLike,
                         k: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """CameraInfo's (distortion_model, D, K) -> (K (3, 3), plumb_bob dist (5,)): the one rule of
    the models and coefficient counts accepted (live CameraInfo, bags, camera_info YAML files).
    A CameraError says what is refused; the caller adds where it came from."""
    try:
        K = np.asarray(k, dtype=np.float64).reshape(-1)
        dist = np.asarray(d, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise CameraError(f"K and D must be numbers, got K {k!r}, D {d!r}") from exc
    if K.size != 9 or not np.all(np.isfinite(K)):
        raise CameraError(f"K must be 9 finite numbers, got {K.tolist()}")
    if not np.all(np.isfinite(dist)):
        raise CameraError(f"non-finite distortion {dist.tolist()}")
    model = str(distortion_model).strip().lower()
    if model not in SUPPORTED_DISTORTION_MODELS:
        raise CameraError(f"distortion model {distortion_model!r} is not supported (plumb_bob, "
                          "rational_polynomial with k4..k6 = 0, none)")
    if model in ("", "none") and np.any(dist != 0):
        raise CameraError(f"distortion model {distortion_model!r} with coefficients "
                          f"{dist.tolist()}")
    if model == "rational_polynomial":
        if np.any(dist[5:8] != 0):
            raise CameraError("rational_polynomial with k4..k6 != 0 is not supported")
        dist = dist[:5]
    if dist.size == 0 or model in ("", "none"):
        dist = np.zeros(5)
    elif dist.size == 4:
        dist = np.concatenate([dist, [0.0]])
    elif dist.size != 5:
        raise CameraError(f"expected 5 plumb_bob coefficients (k1 k2 p1 p2 k3), got {dist.size}")
    return K.reshape(3, 3), dist


class CalibrationError(ValueError):
    """A calibration file that cannot be read; the message names the file, camera and key."""


# Physical bounds every camera must meet, whatever format it came from (Camera.__post_init__,
# check_physical): far beyond any real camera, near enough that a wrong unit or a stray
# exponent (t = 1e308, width = 10**12, k1 = 1e308) is refused instead of lifted silently.
MAX_IMAGE_SIDE = 100_000        # pixels (the largest sensors have ~15,000)
MAX_FOCAL_PX = 1e6              # fx, fy in pixels (a 1000 mm lens on 1 um pixels)
MAX_RADIAL = 1e3                # |k1|, |k2|, |k3| (plumb_bob fits of wide lenses stay < ~50)
MAX_TANGENTIAL = 1.0            # |p1|, |p2| (real lenses: < 0.01)
MAX_WORLD_M = 10_000.0          # a camera centre this far from the world origin: not metres


def _numbers_only(value: Any) -> bool:
    """True if `value` is a number or nested lists of numbers (no strings, no booleans)."""
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "iuf" or (value.dtype.kind == "O" and all(
            _numbers_only(v) for v in value.ravel()))
    if isinstance(value, (list, tuple)):
        return all(_numbers_only(v) for v in value)
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_))


def _as_matrix(value: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    if not _numbers_only(value):
        raise CameraError(f"{what}: expected numbers of shape {shape} (not strings or "
                          f"booleans), got {value!r}"[:300])
    try:
        arr = np.asarray(value, dtype=np.float64)
    except OverflowError as exc:
        raise CameraError(f"{what}: a number too large for a float64") from exc
    except (TypeError, ValueError) as exc:
        raise CameraError(f"{what}: expected numbers of shape {shape}, got {value!r}") from exc
    if arr.size != int(np.prod(shape)):
        raise CameraError(f"{what}: expected {int(np.prod(shape))} numbers (shape {shape}), "
                          f"got shape {arr.shape}")
    arr = arr.reshape(shape)
    if not np.all(np.isfinite(arr)):
        raise CameraError(f"{what}: non-finite value in {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class Camera:
    """A calibrated camera: intrinsics K, plumb_bob distortion, world->camera R, t, image size."""

    name: str
    K: np.ndarray          # (3, 3) pixels
    dist: np.ndarray       # (5,) k1 k2 p1 p2 k3
    R: np.ndarray          # (3, 3) world -> camera rotation
    t: np.ndarray          # (3,) metres: x_cam = R @ X + t
    width: int
    height: int

    def __post_init__(self) -> None:
        K = _as_matrix(self.K, (3, 3), f"camera {self.name!r}: K")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0:
            raise CameraError(f"camera {self.name!r}: K must be [[fx, s, cx], [0, fy, cy], "
                              f"[0, 0, 1]] with fx, fy > 0, got {K.tolist()}")
        if not np.linalg.cond(K) < 1e12:
            raise CameraError(f"camera {self.name!r}: K is (nearly) singular: fx, fy too small "
                              f"for its cx, cy? got {K.tolist()}")
        if max(K[0, 0], K[1, 1]) > MAX_FOCAL_PX or abs(K[0, 1]) > max(K[0, 0], K[1, 1]):
            raise CameraError(f"camera {self.name!r}: key 'K': fx = {K[0, 0]:.6g}, fy = "
                              f"{K[1, 1]:.6g}, skew = {K[0, 1]:.6g}: expected 0 < fx, fy <= "
                              f"{MAX_FOCAL_PX:.0e} px and |skew| <= fx")
        dist = np.asarray(self.dist, dtype=np.float64).ravel()
        if dist.size == 0:
            dist = np.zeros(5)
        elif dist.size == 4:
            dist = np.concatenate([dist, [0.0]])
        dist = _as_matrix(dist, (5,), f"camera {self.name!r}: dist (k1 k2 p1 p2 k3)")
        for i, (coef, bound) in enumerate(zip(("k1", "k2", "p1", "p2", "k3"),
                                              (MAX_RADIAL, MAX_RADIAL, MAX_TANGENTIAL,
                                               MAX_TANGENTIAL, MAX_RADIAL))):
            if not abs(dist[i]) <= bound:
                raise CameraError(f"camera {self.name!r}: key 'dist' (k1 k2 p1 p2 k3): {coef} = "
                                  f"{dist[i]:.6g}: expected |{coef}| <= {bound:g} (no real "
                                  "lens's plumb_bob model is near that)")
        R = _as_matrix(self.R, (3, 3), f"camera {self.name!r}: R")
        err = float(np.abs(R @ R.T - np.eye(3)).max())
        if err > 1e-5 or np.linalg.det(R) < 0:
            raise CameraError(f"camera {self.name!r}: R is not a rotation "
                              f"(max |R R^T - I| = {err:.3g}, det = {np.linalg.det(R):.3g})")
        t = _as_matrix(self.t, (3,), f"camera {self.name!r}: t")
        for key in ("width", "height"):
            value = getattr(self, key)
            if (not _numbers_only(value) or not math.isfinite(value)
                    or not float(value).is_integer() or int(value) <= 0):
                raise CameraError(f"camera {self.name!r}: {key} must be a positive integer, "
                                  f"got {value!r}")
            if int(value) > MAX_IMAGE_SIDE:
                raise CameraError(f"camera {self.name!r}: key {key!r}: {int(value)} px: expected "
                                  f"1..{MAX_IMAGE_SIDE} (no image sensor is that large)")
        for axis, c, side in (("cx", K[0, 2], int(self.width)), ("cy", K[1, 2], int(self.height))):
            if not -side <= c <= 2 * side:
                raise CameraError(f"camera {self.name!r}: key 'K': {axis} = {c:.6g} px is far "
                                  f"outside the {int(self.width)}x{int(self.height)} image "
                                  f"(expected {-side}..{2 * side})")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    # --- construction -------------------------------------------------------------------------
    @classmethod
    def from_camera_info(cls, name: str, *, k: Sequence[float], d: Sequence[float],
                         distortion_model: str, width: int, height: int,
                         R: np.ndarray, t: np.ndarray) -> "Camera":
        """Intrinsics as in sensor_msgs/CameraInfo (k, d, distortion_model) + an extrinsic."""
        try:
            K, dist = plumb_bob_intrinsics(distortion_model, d, k)
        except CameraError as exc:
            raise CameraError(f"camera {name!r}: {exc}") from exc
        return cls(name=name, K=K, dist=dist, R=R, t=t, width=width, height=height)

    def with_intrinsics(self, K: np.ndarray, dist: np.ndarray, width: int, height: int) -> "Camera":
        return Camera(self.name, K, dist, self.R, self.t, width, height)

    # --- derived ------------------------------------------------------------------------------
    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates (3,)."""
        return -self.R.T @ self.t

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0))

    @property
    def r2_limit(self) -> float:
        """Largest normalized radius^2 for which the distortion model is trusted.

        The plumb_bob polynomial can fold back far outside the image; points beyond 1.5x the
        image corners' radius are treated as not visible.
        """
        corners = np.array([[0, 0, 1], [self.width, 0, 1], [0, self.height, 1],
                            [self.width, self.height, 1]], dtype=np.float64)
        norm = (np.linalg.inv(self.K) @ corners.T).T
        return float(1.5 ** 2 * np.max(norm[:, 0] ** 2 + norm[:, 1] ** 2))

    # --- projection ---------------------------------------------------------------------------
    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (N, 3) -> camera coordinates (N, 3)."""
        return np.asarray(points, dtype=np.float64) @ self.R.T + self.t

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points (N, 3) to pixels (N, 2); also returns `in_front` (N,) bool.

        Matches cv2.projectPoints (with distortion) for points in front of the camera. Points
        behind it (z <= 0) get NaN pixels and in_front = False.
        """
        pc = self.to_camera(points)
        z = pc[:, 2]
        in_front = z > 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = distort_and_apply_k(pc[:, :2] / z[:, None], self.K, self.dist)
        uv[~in_front] = np.nan
        return uv, in_front

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """True for pixels (N, 2) inside the image (pixel centres at integers, OpenCV style)."""
        return ((uv[:, 0] >= -0.5) & (uv[:, 0] <= self.width - 0.5)
                & (uv[:, 1] >= -0.5) & (uv[:, 1] <= self.height - 0.5))

    def tensors(self, device: Any = "cpu", dtype: Any = None) -> dict[str, "torch.Tensor"]:
        """K, dist, R, t as torch tensors (float32 unless dtype given), for project_torch."""
        dtype = dtype or torch.float32
        return {k: torch.as_tensor(getattr(self, k), dtype=dtype, device=device)
                for k in ("K", "dist", "R", "t")}


_UNDISTORT_CRITERIA = (3, 100, 1e-12)   # cv2.TERM_CRITERIA_COUNT | EPS, iterations, epsilon


def triangulate(cameras: Sequence[Camera], uv: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Linear (DLT) triangulation of N points seen in V cameras: pixels uv (V, N, 2), valid
    (V, N) bool -> world points (N, 3), NaN where fewer than two views are valid.

    Pixels are undistorted with cv2.undistortPointsIter (iterated to convergence: the default 5
    iterations leave centimetres at the corners of wide lenses); each valid view adds the two rows of
    x P_3 - P_1, y P_3 - P_2 (normalized coordinates, P = [R | t]); the smallest right singular
    vector of every point's system is solved for all points at once."""
    import cv2
    uv = np.asarray(uv, dtype=np.float64)
    valid = np.asarray(valid, bool) & np.isfinite(uv).all(-1)
    V, N = valid.shape
    rows = np.zeros((N, 2 * V, 4))
    for v, cam in enumerate(cameras):
        if not valid[v].any():
            continue
        # cv2's stubs miss that R and P may be None (no rectification, normalised output)
        xy = cv2.undistortPointsIter(np.nan_to_num(uv[v]).reshape(-1, 1, 2), cam.K, cam.dist,
                                     None, None, _UNDISTORT_CRITERIA  # type: ignore[call-overload]
                                     ).reshape(-1, 2)
        P = np.c_[cam.R, cam.t.reshape(3, 1)]
        w = valid[v, :, None]
        rows[:, 2 * v] = w * (xy[:, :1] * P[2] - P[0])
        rows[:, 2 * v + 1] = w * (xy[:, 1:] * P[2] - P[1])
    out = np.full((N, 3), np.nan)
    ok = valid.sum(0) >= 2
    if ok.any():
        X = np.linalg.svd(rows[ok])[2][:, -1]                          # (n, 4) homogeneous
        with np.errstate(divide="ignore", invalid="ignore"):
            out[ok] = X[:, :3] / X[:, 3:]
    return out


def distort_and_apply_k(xy: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Normalized image points (N, 2) -> pixels (N, 2), OpenCV plumb_bob model."""
    k1, k2, p1, p2, k3 = dist
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    u = K[0, 0] * xd + K[0, 1] * yd + K[0, 2]
    v = K[1, 1] * yd + K[1, 2]
    return np.stack([u, v], axis=1)


def project_torch(points: "torch.Tensor", K: "torch.Tensor", dist: "torch.Tensor",
                  R: "torch.Tensor", t: "torch.Tensor") -> tuple["torch.Tensor", "torch.Tensor"]:
    """Batched, differentiable projection.

    points (..., P, 3) world; K (..., 3, 3); dist (..., 5); R (..., 3, 3); t (..., 3); leading
    dims broadcast (e.g. points (1, 1, P, 3) with cameras (B, V, ...)). Returns pixels
    (..., P, 2) and camera depth z (..., P). Points with z <= 0 get non-finite pixels: mask them.
    """
    pc = torch.einsum("...ij,...pj->...pi", R, points) + t.unsqueeze(-2)  # (..., P, 3)
    z = pc[..., 2]
    x = pc[..., 0] / z
    y = pc[..., 1] / z
    k1, k2, p1, p2, k3 = (dist[..., i, None] for i in range(5))
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    u = K[..., 0, 0, None] * xd + K[..., 0, 1, None] * yd + K[..., 0, 2, None]
    v = K[..., 1, 1, None] * yd + K[..., 1, 2, None]
    return torch.stack([u, v], dim=-1), z


# ------------------------------------------------------------------------------------------------
# Calibration files
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Space:
    """The detection space S: an axis-aligned box in world metres."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]


@dataclass
class Calibration:
    """Cameras by name, optional detection space and optional ROS topics per camera."""

    cameras: dict[str, Camera]
    space: Space | None = None
    image_topics: dict[str, str] = field(default_factory=dict)
    camera_info_topics: dict[str, str] = field(default_factory=dict)
    source: str = ""

    def subset(self, names: Sequence[str]) -> "Calibration":
        missing = [n for n in names if n not in self.cameras]
        if missing:
            raise CalibrationError(f"{self.source}: cameras {missing} not in the calibration "
                                   f"(it has {sorted(self.cameras)})")
        return Calibration({n: self.cameras[n] for n in names}, self.space,
                           {n: v for n, v in self.image_topics.items() if n in names},
                           {n: v for n, v in self.camera_info_topics.items() if n in names},
                           self.source)


_YAML_CAMERA_KEYS = {"width", "height", "K", "dist", "R", "t", "image_topic", "camera_info_topic",
                     "camera_info_file"}
_YAML_REQUIRED = ("width", "height", "K", "R", "t")
_INTRINSIC_KEYS = ("width", "height", "K", "dist")


def load_calibration(path: str | Path, units: str | None = None,
                     up: str | None = None) -> Calibration:
    """Read a calibration (a file, or EasyMocap's directory) into world metres, z up; see
    `_load_calibration`. Every failure is a CalibrationError naming the file (no camera, a
    duplicate camera name, text that is not UTF-8, a number no float holds)."""
    try:
        calib = _load_calibration(path, units, up)
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"{path}: not UTF-8 text (byte {exc.start}: "
                               f"{exc.object[exc.start:exc.start + 1]!r})") from exc
    except OverflowError as exc:
        raise CalibrationError(f"{path}: a number too large for a float64 ({exc})") from exc
    except (OSError, RecursionError, MemoryError) as exc:
        raise CalibrationError(f"{path}: cannot read: {type(exc).__name__}: {exc}") from exc
    if not calib.cameras:
        raise CalibrationError(f"{path}: no cameras (key 'cameras' is empty)")
    check_physical(calib, path)
    return calib


def check_physical(calib: Calibration, path: str | Path) -> None:
    """The bounds that depend on the world's unit, checked once it is metres: every camera
    centre within MAX_WORLD_M of the origin (Camera itself checks the rest, in every format)."""
    for name, cam in calib.cameras.items():
        distance = float(np.linalg.norm(cam.center))
        if not distance <= MAX_WORLD_M:
            raise CalibrationError(f"{path}: camera {name!r}: key 't': the camera centre is "
                                   f"{distance:.3g} m from the world origin; expected within "
                                   f"{MAX_WORLD_M:.0f} m (translations in another unit?)")


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses a key given twice in one mapping (YAML itself forbids it;
    PyYAML keeps the last)."""


def _unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> Any:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            dup = key in seen
            seen.add(key)
        except TypeError:
            continue
        if dup:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (a camera name given twice?)",
                key_node.start_mark)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def _json_unique(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r} (a camera name given twice?)")
        out[key] = value
    return out


def yaml_error_line(exc: yaml.YAMLError) -> str:
    """A YAML error in one line: the problem and where (PyYAML's text spans several lines)."""
    problem = getattr(exc, "problem", None)
    mark = getattr(exc, "problem_mark", None)
    if problem is None:
        return " ".join(str(exc).split())
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"{problem}{where}"


def load_yaml_unique(text: str) -> Any:
    """yaml.safe_load, refusing duplicate keys (yaml.YAMLError)."""
    return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)


def load_json_unique(text: str) -> Any:
    """json.loads, refusing duplicate keys (ValueError)."""
    return json.loads(text, object_pairs_hook=_json_unique)


def _load_calibration(path: str | Path, units: str | None = None,
                      up: str | None = None) -> Calibration:
    """Read a calibration (a file, or EasyMocap's directory) into world metres, z up.

    `units` (m, cm, mm) and `up` (the file's up direction, calib_formats.parse_up) convert the
    files of other tools (EasyMocap, Calib.toml); without `up` their world must already be z up.
    """
    from . import calib_formats as cf
    path = Path(path)
    if path.is_dir() or path.suffix.lower() == ".toml" or _is_filestorage(path):
        calib = (cf.load_calib_toml(path, units or "m") if path.suffix.lower() == ".toml"
                 else cf.scale_world(cf.load_easymocap(path), cf.UNITS[units or "m"]))
        if up is not None:
            try:
                calib = cf.rotate_world(calib, cf.up_rotation(cf.parse_up(up)))
            except ValueError as exc:
                raise CalibrationError(f"{path}: {exc}") from exc
        else:
            cf.check_world(calib, path)
        return calib
    if units is not None or up is not None:
        raise CalibrationError(f"{path}: --units / --up apply to the files of other tools "
                               "(EasyMocap intri/extri.yml, Calib.toml); this format has "
                               "fixed units and axes")
    if not path.is_file():
        raise CalibrationError(f"{path}: calibration file not found")
    text = path.read_bytes().decode("utf-8")
    if path.suffix.lower() in (".yaml", ".yml"):
        try:
            data = load_yaml_unique(text)
        except yaml.YAMLError as exc:
            raise CalibrationError(f"{path}: not valid YAML: {yaml_error_line(exc)}") from exc
        if cf.is_camera_info_yaml(data):
            raise CalibrationError(
                f"{path}: a ROS camera_calibration file (one camera's intrinsics, no pose): "
                "refer to it from a calibration YAML of ours, per camera "
                "`camera_info_file: <this file>` beside R and t")
        return _calibration_from_ours(data, path)
    try:
        data = load_json_unique(text)
    except ValueError as exc:  # JSONDecodeError, a duplicate key
        raise CalibrationError(f"{path}: not valid JSON: {exc}") from exc
    if isinstance(data, dict) and isinstance(data.get("cameras"), list):
        return _calibration_from_panoptic(data, path)
    if isinstance(data, dict) and isinstance(data.get("cameras"), dict):
        return _calibration_from_ours(data, path)
    if isinstance(data, dict) and data and all(isinstance(v, dict) and "fx" in v
                                               for v in data.values()):
        return _calibration_from_voxelpose(data, path)
    raise CalibrationError(f"{path}: unknown calibration format: expected our schema "
                           "(top-level 'cameras' mapping), Panoptic ('cameras' list) or "
                           "VoxelPose (camera id -> {R, T, fx, fy, cx, cy, k, p})")


def _is_filestorage(path: Path) -> bool:
    """OpenCV FileStorage YAML (EasyMocap's intri/extri.yml) starts with '%YAML:1.0'."""
    try:
        with path.open("rb") as f:
            return f.read(6) == b"%YAML:"
    except OSError:
        return False


def _camera(path: Path, name: str, build: Any) -> Camera:
    try:
        return build()
    except CameraError as exc:
        raise CalibrationError(f"{path}: {exc}") from exc
    except KeyError as exc:
        raise CalibrationError(f"{path}: camera {name!r}: missing key {exc.args[0]!r}") from exc
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{path}: camera {name!r}: {exc}") from exc


def _calibration_from_ours(data: Any, path: Path) -> Calibration:
    if not isinstance(data, dict) or not isinstance(data.get("cameras"), dict):
        raise CalibrationError(f"{path}: missing key 'cameras' (a mapping of camera name -> "
                               "parameters)")
    unknown_top = set(data) - {"cameras", "space"}
    if unknown_top:
        raise CalibrationError(f"{path}: unknown top-level key(s) {sorted(unknown_top)}; "
                               "expected 'cameras' and optional 'space'")
    cams: dict[str, Camera] = {}
    image_topics: dict[str, str] = {}
    info_topics: dict[str, str] = {}
    for name, entry in data["cameras"].items():
        name = str(name)
        if not isinstance(entry, dict):
            raise CalibrationError(f"{path}: camera {name!r}: expected a mapping, got {entry!r}")
        unknown = set(entry) - _YAML_CAMERA_KEYS
        if unknown:
            raise CalibrationError(f"{path}: camera {name!r}: unknown key(s) {sorted(unknown)}; "
                                   f"expected {sorted(_YAML_CAMERA_KEYS)}")
        if "camera_info_file" in entry:
            entry = _with_camera_info(entry, name, path)
        for key in _YAML_REQUIRED:
            if key not in entry:
                raise CalibrationError(f"{path}: camera {name!r}: missing key {key!r}")
        for key, n in (("K", 9), ("R", 9), ("t", 3), ("dist", 5)):
            if key in entry and (not isinstance(entry[key], list) or len(entry[key]) != n
                                 or not _numbers_only(entry[key])):
                raise CalibrationError(f"{path}: camera {name!r}: key {key!r}: expected a list "
                                       f"of {n} numbers, got {entry[key]!r}")
        cams[name] = _camera(path, name, lambda e=entry, n=name: Camera(
            n, np.asarray(e["K"], dtype=float), np.asarray(e.get("dist", [0] * 5), dtype=float),
            np.asarray(e["R"], dtype=float), np.asarray(e["t"], dtype=float),
            e["width"], e["height"]))
        for key, table in (("image_topic", image_topics), ("camera_info_topic", info_topics)):
            if key in entry:
                if not isinstance(entry[key], str):
                    raise CalibrationError(f"{path}: camera {name!r}: key {key!r}: expected a "
                                           f"string, got {entry[key]!r}")
                table[name] = entry[key]
    return Calibration(cams, _space(data.get("space"), path), image_topics, info_topics, str(path))


def _with_camera_info(entry: dict, name: str, path: Path) -> dict:
    """A camera entry whose intrinsics come from a ROS camera_calibration YAML."""
    from .calib_formats import load_camera_info_yaml
    ref = entry["camera_info_file"]
    if not isinstance(ref, str) or not ref:
        raise CalibrationError(f"{path}: camera {name!r}: key 'camera_info_file': expected a "
                               f"file name, got {ref!r}")
    both = [k for k in _INTRINSIC_KEYS if k in entry]
    if both:
        raise CalibrationError(f"{path}: camera {name!r}: keys {both} and 'camera_info_file' "
                               "both give intrinsics; keep one")
    info_path = Path(ref) if Path(ref).is_absolute() else path.parent / ref
    out = {k: v for k, v in entry.items() if k != "camera_info_file"}
    out.update(load_camera_info_yaml(info_path, name))
    return out


def _space(entry: Any, path: Path) -> Space | None:
    if entry is None:
        return None
    if not isinstance(entry, dict) or set(entry) != {"center", "size"}:
        raise CalibrationError(f"{path}: key 'space': expected a mapping with 'center' and "
                               f"'size' (3 numbers each, metres), got {entry!r}")
    vals = {}
    for key in ("center", "size"):
        v = entry[key]
        if (not isinstance(v, list) or len(v) != 3
                or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v)):
            raise CalibrationError(f"{path}: key 'space.{key}': expected 3 finite numbers, "
                                   f"got {v!r}")
        vals[key] = tuple(float(x) for x in v)
    if min(vals["size"]) <= 0:
        raise CalibrationError(f"{path}: key 'space.size': sizes must be > 0, got {vals['size']}")
    return Space(vals["center"], vals["size"])  # type: ignore[arg-type]


def _calibration_from_panoptic(data: dict, path: Path) -> Calibration:
    cams: dict[str, Camera] = {}
    for i, entry in enumerate(data["cameras"]):
        name = str(entry.get("name", i)) if isinstance(entry, dict) else str(i)

        if name in cams:
            raise CalibrationError(f"{path}: camera {name!r}: key 'name': a second camera of "
                                   f"that name (entry {i} of 'cameras'); names must be unique")

        def build(e: dict = entry, n: str = name) -> Camera:
            R_pan = _as_matrix(e["R"], (3, 3), f"camera {n!r}: R")
            t_pan = _as_matrix(e["t"], (3,), f"camera {n!r}: t")
            width, height = e["resolution"]
            return Camera(n, e["K"], e["distCoef"], R_pan @ PANOPTIC_TO_WORLD.T, t_pan / 100.0,
                          width, height)
        cams[name] = _camera(path, name, build)
    return Calibration(cams, None, source=str(path))


def _calibration_from_voxelpose(data: dict, path: Path) -> Calibration:
    cams: dict[str, Camera] = {}
    for name, e in data.items():
        name = str(name)

        def build(e: dict = e, n: str = name) -> Camera:
            R = _as_matrix(e["R"], (3, 3), f"camera {n!r}: R")
            T = _as_matrix(e["T"], (3,), f"camera {n!r}: T") / 1000.0
            k = np.asarray(e["k"], dtype=float).ravel()
            p = np.asarray(e["p"], dtype=float).ravel()
            if k.size != 3 or p.size != 2:
                raise CameraError(f"camera {n!r}: expected k = [k1, k2, k3] and p = [p1, p2]")
            K = _as_matrix([[e["fx"], 0, e["cx"]], [0, e["fy"], e["cy"]], [0, 0, 1]], (3, 3),
                           f"camera {n!r}: K")
            # The format carries no image size; without width/height keys use 2 * (cx, cy).
            width = e.get("width", int(round(2 * e["cx"])))
            height = e.get("height", int(round(2 * e["cy"])))
            return Camera(n, K, np.array([k[0], k[1], p[0], p[1], k[2]]), R, -R @ T, width, height)
        cams[name] = _camera(path, name, build)
    return Calibration(cams, None, source=str(path))


def calibration_to_dict(calib: Calibration) -> dict:
    """Our YAML schema as plain Python data."""
    cams: dict[str, dict] = {}
    for name, c in calib.cameras.items():
        entry: dict[str, Any] = {
            "width": c.width, "height": c.height,
            "K": [float(x) for x in c.K.ravel()], "dist": [float(x) for x in c.dist],
            "R": [float(x) for x in c.R.ravel()], "t": [float(x) for x in c.t],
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
    from .outfiles import write_text_atomic
    write_text_atomic(path, yaml.safe_dump(calibration_to_dict(calib), sort_keys=False))


def camera_from_mapping(name: str, entry: Mapping[str, Any]) -> Camera:
    """A Camera from one entry of our schema (used by tests and tools that build rigs in code)."""
    return Camera(name, np.asarray(entry["K"], float), np.asarray(entry.get("dist", [0] * 5), float),
                  np.asarray(entry["R"], float), np.asarray(entry["t"], float),
                  entry["width"], entry["height"])


def look_at(eye: ArrayLike, target: ArrayLike,
            up: ArrayLike = (0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """World->camera R, t for a camera at `eye` looking at `target` (OpenCV axes: x right,
    y down, z forward)."""
    eye_a = np.asarray(eye, dtype=np.float64)
    fwd = np.asarray(target, dtype=np.float64) - eye_a
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(right) < 1e-9:  # looking straight along `up`
        right = np.cross(fwd, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    R = np.stack([right, down, fwd])
    return R, -R @ eye_a
