"""The camera model: one exact pinhole + OpenCV plumb_bob model, no ROS import.

World frame everywhere in light3dpose: metres, z up (REP-103). A camera maps a world point X to
camera coordinates x_cam = R @ X + t, then to pixels with K and the OpenCV distortion
(k1, k2, p1, p2, k3), exactly as `cv2.projectPoints` does. Calibration files (ours and other
tools') are read by the `calib` package into these cameras.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

try:  # torch is optional for the numpy half of this module
    import torch
except ImportError:  # pragma: no cover
    torch = None  # type: ignore[assignment]

SUPPORTED_DISTORTION_MODELS = ("plumb_bob", "rational_polynomial", "none", "")
"""CameraInfo distortion models read (any case); rational_polynomial only with k4..k6 = 0."""

# The visibility rule, the same for numpy and torch code (projection, unprojection, refinement):
# a point is seen by a camera when it is in front (depth > MIN_DEPTH), within the distortion
# trust radius (normalized r^2 <= R2_LIMIT_FACTOR x the image corners' r^2: beyond it the
# plumb_bob polynomial can fold far points back into the image) and its pixel is inside the
# image ([-0.5, W - 0.5] x [-0.5, H - 0.5], pixel centres at integers).
MIN_DEPTH = 1e-6
"""Camera depth (metres) beyond which a point is in front of the camera."""
R2_LIMIT_FACTOR = 1.5**2
"""The distortion model is trusted up to this factor times the image corners' radius^2."""


class CameraError(ValueError):
    """Invalid camera parameters."""


def plumb_bob_intrinsics(distortion_model: str, d: ArrayLike, k: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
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
        raise CameraError(
            f"distortion model {distortion_model!r} is not supported (plumb_bob, "
            "rational_polynomial with k4..k6 = 0, none)"
        )
    if model in ("", "none") and np.any(dist != 0):
        raise CameraError(f"distortion model {distortion_model!r} with coefficients {dist.tolist()}")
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


# Physical bounds every camera meets, whatever built it (a calibration file of any format, a
# live CameraInfo): far beyond any real camera, near enough that a wrong unit or a stray
# exponent (width = 10**12, k1 = 1e308) is refused instead of lifted silently. The bound that
# needs the world in metres (camera centres) is calib.validate.check_centres.
MAX_IMAGE_SIDE = 100_000  # pixels (the largest sensors have ~15,000)
MAX_FOCAL_PX = 1e6  # fx, fy in pixels (a 1000 mm lens on 1 um pixels)
MAX_RADIAL = 1e3  # |k1|, |k2|, |k3| (plumb_bob fits of wide lenses stay < ~50)
MAX_TANGENTIAL = 1.0  # |p1|, |p2| (real lenses: < 0.01)


def numbers_only(value: Any) -> bool:
    """True if `value` is a number or nested lists of numbers (no strings, no booleans)."""
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "iuf" or (
            value.dtype.kind == "O" and all(numbers_only(v) for v in value.ravel())
        )
    if isinstance(value, (list, tuple)):
        return all(numbers_only(v) for v in value)
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def as_matrix(value: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    """`value` as a float64 array of `shape`, all finite; CameraError names `what` otherwise."""
    if not numbers_only(value):
        raise CameraError(
            f"{what}: expected numbers of shape {shape} (not strings or booleans), got {value!r}"[:300]
        )
    try:
        arr = np.asarray(value, dtype=np.float64)
    except OverflowError as exc:
        raise CameraError(f"{what}: a number too large for a float64") from exc
    except (TypeError, ValueError) as exc:
        raise CameraError(f"{what}: expected numbers of shape {shape}, got {value!r}") from exc
    if arr.size != int(np.prod(shape)):
        raise CameraError(
            f"{what}: expected {int(np.prod(shape))} numbers (shape {shape}), got shape {arr.shape}"
        )
    arr = arr.reshape(shape)
    if not np.all(np.isfinite(arr)):
        raise CameraError(f"{what}: non-finite value in {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class Camera:
    """A calibrated camera: intrinsics K, plumb_bob distortion, world->camera R, t, image size."""

    name: str
    K: np.ndarray  # (3, 3) pixels
    dist: np.ndarray  # (5,) k1 k2 p1 p2 k3
    R: np.ndarray  # (3, 3) world -> camera rotation
    t: np.ndarray  # (3,) metres: x_cam = R @ X + t
    width: int
    height: int

    def __post_init__(self) -> None:
        K = as_matrix(self.K, (3, 3), f"camera {self.name!r}: K")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0:
            raise CameraError(
                f"camera {self.name!r}: K must be [[fx, s, cx], [0, fy, cy], "
                f"[0, 0, 1]] with fx, fy > 0, got {K.tolist()}"
            )
        if not np.linalg.cond(K) < 1e12:
            raise CameraError(
                f"camera {self.name!r}: K is (nearly) singular: fx, fy too small "
                f"for its cx, cy? got {K.tolist()}"
            )
        if max(K[0, 0], K[1, 1]) > MAX_FOCAL_PX or abs(K[0, 1]) > max(K[0, 0], K[1, 1]):
            raise CameraError(
                f"camera {self.name!r}: key 'K': fx = {K[0, 0]:.6g}, fy = "
                f"{K[1, 1]:.6g}, skew = {K[0, 1]:.6g}: expected 0 < fx, fy <= "
                f"{MAX_FOCAL_PX:.0e} px and |skew| <= fx"
            )
        dist = np.asarray(self.dist, dtype=np.float64).ravel()
        if dist.size == 0:
            dist = np.zeros(5)
        elif dist.size == 4:
            dist = np.concatenate([dist, [0.0]])
        dist = as_matrix(dist, (5,), f"camera {self.name!r}: dist (k1 k2 p1 p2 k3)")
        for i, (coef, bound) in enumerate(
            zip(
                ("k1", "k2", "p1", "p2", "k3"),
                (MAX_RADIAL, MAX_RADIAL, MAX_TANGENTIAL, MAX_TANGENTIAL, MAX_RADIAL),
            )
        ):
            if not abs(dist[i]) <= bound:
                raise CameraError(
                    f"camera {self.name!r}: key 'dist' (k1 k2 p1 p2 k3): {coef} = "
                    f"{dist[i]:.6g}: expected |{coef}| <= {bound:g} (no real "
                    "lens's plumb_bob model is near that)"
                )
        R = as_matrix(self.R, (3, 3), f"camera {self.name!r}: R")
        err = float(np.abs(R @ R.T - np.eye(3)).max())
        if err > 1e-5 or np.linalg.det(R) < 0:
            raise CameraError(
                f"camera {self.name!r}: R is not a rotation "
                f"(max |R R^T - I| = {err:.3g}, det = {np.linalg.det(R):.3g})"
            )
        t = as_matrix(self.t, (3,), f"camera {self.name!r}: t")
        for key in ("width", "height"):
            value = getattr(self, key)
            if (
                not numbers_only(value)
                or not math.isfinite(value)
                or not float(value).is_integer()
                or int(value) <= 0
            ):
                raise CameraError(f"camera {self.name!r}: {key} must be a positive integer, got {value!r}")
            if int(value) > MAX_IMAGE_SIDE:
                raise CameraError(
                    f"camera {self.name!r}: key {key!r}: {int(value)} px: expected "
                    f"1..{MAX_IMAGE_SIDE} (no image sensor is that large)"
                )
        for axis, c, side in (("cx", K[0, 2], int(self.width)), ("cy", K[1, 2], int(self.height))):
            if not -side <= c <= 2 * side:
                raise CameraError(
                    f"camera {self.name!r}: key 'K': {axis} = {c:.6g} px is far "
                    f"outside the {int(self.width)}x{int(self.height)} image "
                    f"(expected {-side}..{2 * side})"
                )
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    # --- construction -------------------------------------------------------------------------
    @classmethod
    def from_camera_info(
        cls,
        name: str,
        *,
        k: Sequence[float],
        d: Sequence[float],
        distortion_model: str,
        width: int,
        height: int,
        R: np.ndarray,
        t: np.ndarray,
    ) -> Camera:
        """Intrinsics as in sensor_msgs/CameraInfo (k, d, distortion_model) + an extrinsic."""
        try:
            K, dist = plumb_bob_intrinsics(distortion_model, d, k)
        except CameraError as exc:
            raise CameraError(f"camera {name!r}: {exc}") from exc
        return cls(name=name, K=K, dist=dist, R=R, t=t, width=width, height=height)

    def with_intrinsics(self, K: np.ndarray, dist: np.ndarray, width: int, height: int) -> Camera:
        """The same pose with other intrinsics (checked like any camera)."""
        return Camera(self.name, K, dist, self.R, self.t, width, height)

    def scaled(self, width: int, height: int) -> Camera:
        """This camera for its images resized to width x height: fx, skew and cx scale with the
        width, fy and cy with the height, pixel centres at integers (u' = (u + 0.5) s - 0.5).
        Distortion and pose stay (they act on normalized coordinates). Whether the resize is
        uniform is the caller's judgement."""
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0] *= sx
        K[1] *= sy
        K[0, 2] = (self.K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (self.K[1, 2] + 0.5) * sy - 0.5
        return self.with_intrinsics(K, self.dist, width, height)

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
        corners = np.array(
            [[0, 0, 1], [self.width, 0, 1], [0, self.height, 1], [self.width, self.height, 1]],
            dtype=np.float64,
        )
        norm = (np.linalg.inv(self.K) @ corners.T).T
        return float(R2_LIMIT_FACTOR * np.max(norm[:, 0] ** 2 + norm[:, 1] ** 2))

    # --- projection ---------------------------------------------------------------------------
    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (N, 3) -> camera coordinates (N, 3)."""
        return np.asarray(points, dtype=np.float64) @ self.R.T + self.t

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points (N, 3) to pixels (N, 2); also returns `in_front` (N,) bool.

        Matches cv2.projectPoints (with distortion) for points in front of the camera. Points
        behind it (`in_front`: depth <= MIN_DEPTH) get NaN pixels and in_front = False.
        """
        pc = self.to_camera(points)
        z = pc[:, 2]
        in_front = z > MIN_DEPTH
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = distort_and_apply_k(pc[:, :2] / z[:, None], self.K, self.dist)
        uv[~in_front] = np.nan
        return uv, in_front

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """True for pixels (N, 2) inside the image (pixel centres at integers, OpenCV style)."""
        return in_image(uv[:, 0], uv[:, 1], self.width, self.height)


_UNDISTORT_CRITERIA = (3, 100, 1e-12)  # cv2.TERM_CRITERIA_COUNT | EPS, iterations, epsilon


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
        xy = cv2.undistortPointsIter(
            np.nan_to_num(uv[v]).reshape(-1, 1, 2),
            cam.K,
            cam.dist,
            None,
            None,
            _UNDISTORT_CRITERIA,  # type: ignore[call-overload]
        ).reshape(-1, 2)
        P = np.c_[cam.R, cam.t.reshape(3, 1)]
        w = valid[v, :, None]
        rows[:, 2 * v] = w * (xy[:, :1] * P[2] - P[0])
        rows[:, 2 * v + 1] = w * (xy[:, 1:] * P[2] - P[1])
    out = np.full((N, 3), np.nan)
    ok = valid.sum(0) >= 2
    if ok.any():
        X = np.linalg.svd(rows[ok])[2][:, -1]  # (n, 4) homogeneous
        with np.errstate(divide="ignore", invalid="ignore"):
            out[ok] = X[:, :3] / X[:, 3:]
    return out


# --- the projection rule, numpy and torch side by side ------------------------------------------
# plumb_bob, in_front, in_image take numpy arrays and torch tensors alike (the same arithmetic
# in the same order, so both give the same numbers); the r2 limit has one function per library.
def plumb_bob(
    x: Any,
    y: Any,
    k1: Any,
    k2: Any,
    p1: Any,
    p2: Any,
    k3: Any,
    *,
    radial: bool = True,
    tangential: bool = True,
) -> tuple[Any, Any, Any]:
    """OpenCV plumb_bob distortion of normalized coordinates x, y (numpy or torch, broadcasting
    with the coefficients) -> (xd, yd, r2). `radial` / `tangential` False skip terms whose
    coefficients are all zero (the result is the same for finite points)."""
    r2 = x * x + y * y
    if radial:
        scale = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd, yd = x * scale, y * scale
    else:
        xd, yd = x, y
    if tangential:
        xd = xd + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = yd + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd, yd, r2


def in_front(z: Any) -> Any:
    """Camera depths (numpy or torch) -> True where the point is in front of the camera."""
    return z > MIN_DEPTH


def in_image(u: Any, v: Any, width: Any, height: Any) -> Any:
    """Pixels (numpy or torch) -> True inside a width x height image (centres at integers)."""
    return (u >= -0.5) & (u <= width - 0.5) & (v >= -0.5) & (v <= height - 0.5)


def distort_and_apply_k(xy: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Normalized image points (N, 2) -> pixels (N, 2), OpenCV plumb_bob model."""
    xd, yd, _ = plumb_bob(xy[:, 0], xy[:, 1], *dist)
    u = K[0, 0] * xd + K[0, 1] * yd + K[0, 2]
    v = K[1, 1] * yd + K[1, 2]
    return np.stack([u, v], axis=1)


def r2_limit_torch(K: torch.Tensor, image_size: torch.Tensor) -> torch.Tensor:
    """Camera.r2_limit for batched K (..., 3, 3) and image_size (..., 2) [width, height] -> (...)."""
    w, h = image_size[..., 0], image_size[..., 1]
    zeros, ones = torch.zeros_like(w), torch.ones_like(w)
    corners = torch.stack(
        [
            torch.stack([zeros, zeros, ones], -1),
            torch.stack([w, zeros, ones], -1),
            torch.stack([zeros, h, ones], -1),
            torch.stack([w, h, ones], -1),
        ],
        -2,
    )
    norm = torch.einsum("...ij,...cj->...ci", torch.linalg.inv(K), corners)  # (..., 4, 3)
    return R2_LIMIT_FACTOR * (norm[..., 0] ** 2 + norm[..., 1] ** 2).amax(-1)


def project_torch(
    points: torch.Tensor, K: torch.Tensor, dist: torch.Tensor, R: torch.Tensor, t: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Batched, differentiable projection.

    points (..., P, 3) world; K (..., 3, 3); dist (..., 5); R (..., 3, 3); t (..., 3); leading
    dims broadcast (e.g. points (1, 1, P, 3) with cameras (B, V, ...)). Returns pixels
    (..., P, 2) and camera depth z (..., P). Points with z <= 0 get non-finite pixels: mask them.
    """
    uv, z, _ = _project_torch(points, K, dist, R, t)
    return uv, z


def _project_torch(
    points: torch.Tensor, K: torch.Tensor, dist: torch.Tensor, R: torch.Tensor, t: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """project_torch, also returning the undistorted normalized radius^2 (..., P)."""
    pc = torch.einsum("...ij,...pj->...pi", R, points) + t.unsqueeze(-2)  # (..., P, 3)
    z = pc[..., 2]
    x = pc[..., 0] / z
    y = pc[..., 1] / z
    xd, yd, r2 = plumb_bob(x, y, *(dist[..., i, None] for i in range(5)))
    u = K[..., 0, 0, None] * xd + K[..., 0, 1, None] * yd + K[..., 0, 2, None]
    v = K[..., 1, 1, None] * yd + K[..., 1, 2, None]
    return torch.stack([u, v], dim=-1), z, r2


def visibility_torch(
    points: torch.Tensor,
    K: torch.Tensor,
    dist: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
    image_size: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Project world points (B or 1, 1, N, 3) with cameras (B, V, ...) (image_size (B, V, 2)
    [width, height]) -> image pixels (B, V, N, 2) and the (B, V, N) bool mask of the points
    each view sees (the visibility rule above)."""
    uv, z, r2 = _project_torch(points, K, dist, R, t)  # (B, V, N, 2), (B, V, N)
    with torch.no_grad():
        trusted = r2 <= r2_limit_torch(K, image_size).unsqueeze(-1)
        w = image_size[..., 0].unsqueeze(-1)
        h = image_size[..., 1].unsqueeze(-1)
        seen = in_front(z) & trusted & in_image(uv[..., 0], uv[..., 1], w, h)
    return uv, seen


def look_at(
    eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)
) -> tuple[np.ndarray, np.ndarray]:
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
