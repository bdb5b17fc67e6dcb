"""Camera rigs for training and evaluation: random calibrated rigs and the real Panoptic HD rigs.

Random rigs put 1-10 cameras around (or on one side of) the space at random distances, heights,
pitches, focal lengths and image sizes, each looking at a random point of the space, so that a
model trained over them works on any calibrated rig. The Panoptic HD rigs (31 cameras of the
Panoptic dome, read from ../shared/data) are the real rigs mixed into training and used by eval.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path
from typing import Final

import numpy as np

from ..calib.load import load_calibration
from ..geometry import Camera, look_at

IMAGE_SIZES: Final[tuple[tuple[int, int], ...]] = (
    (1920, 1080),
    (1280, 720),
    (640, 480),
    (1280, 1024),
    (1024, 768),
    (640, 360),
    (1080, 1920),
)
IMAGE_SIZE_WEIGHTS: Final[tuple[float, ...]] = (0.3, 0.25, 0.15, 0.08, 0.1, 0.07, 0.05)


def random_camera(
    rng: np.random.Generator,
    name: str,
    azimuth: float,
    center: Sequence[float],
    radius: tuple[float, float] = (3.0, 8.0),
    height: tuple[float, float] = (0.6, 4.5),
) -> Camera:
    """One camera at `azimuth` (radians) around `center`, looking at a random point near it."""
    c = np.asarray(center, dtype=np.float64)
    dist = rng.uniform(*radius)
    eye = np.array([c[0] + dist * np.cos(azimuth), c[1] + dist * np.sin(azimuth), rng.uniform(*height)])
    target = np.array([c[0] + rng.uniform(-1.0, 1.0), c[1] + rng.uniform(-1.0, 1.0), rng.uniform(0.4, 1.4)])
    R, _ = look_at(eye, target)
    roll = np.radians(rng.normal(0.0, 3.0))
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]]) @ R
    w, h = IMAGE_SIZES[int(rng.choice(len(IMAGE_SIZES), p=IMAGE_SIZE_WEIGHTS))]
    # Horizontal field of view 45-100 degrees, so that the space mostly fits in the image.
    fov = np.radians(rng.uniform(45.0, 100.0))
    f = 0.5 * max(w, h) / np.tan(0.5 * fov) if w >= h else 0.5 * h / np.tan(0.5 * fov)
    fx = f * rng.uniform(0.99, 1.01)
    K = np.array(
        [
            [fx, 0.0, w / 2 + rng.normal(0, 0.01 * w)],
            [0.0, f, h / 2 + rng.normal(0, 0.01 * h)],
            [0.0, 0.0, 1.0],
        ]
    )
    dist_coef = np.zeros(5)
    if rng.random() < 0.3:
        dist_coef[:2] = rng.normal(0.0, [0.05, 0.02])
    return Camera(name, K, dist_coef, R, -R @ eye, w, h)


def random_rig(
    rng: np.random.Generator,
    num_views: int,
    center: Sequence[float] = (0.0, 0.0),
    one_sided_prob: float = 0.25,
) -> list[Camera]:
    """`num_views` random cameras around `center` (x, y); some rigs cover one side only."""
    if rng.random() < one_sided_prob:
        span = rng.uniform(np.radians(60), np.radians(180))
    else:
        span = 2 * np.pi
    start = rng.uniform(0, 2 * np.pi)
    if span >= 2 * np.pi - 1e-9:
        base = start + np.arange(num_views) * span / num_views
        az = base + rng.uniform(-0.5, 0.5, num_views) * span / max(num_views, 1)
    else:
        az = start + rng.uniform(0, span, num_views)
    return [random_camera(rng, f"cam{i}", float(a), center) for i, a in enumerate(az)]


def data_dir() -> Path:
    """The shared data folder beside the repository (../shared/data)."""
    return Path(__file__).resolve().parents[3] / "shared" / "data"


@functools.cache
def panoptic_hd_rigs(root: str | None = None) -> tuple[tuple[Camera, ...], ...]:
    """The real Panoptic HD rigs found under `root` (default ../shared/data): 31 cameras each.

    Empty when the data folder is not there (an installed package without the data).
    """
    base = Path(root) if root else data_dir()
    files = sorted(base.glob("panoptic_band_gt/*/calibration_*.json"))
    files += sorted(base.glob("panoptic_demo/camera_parameters.json"))
    rigs = []
    for f in files:
        calib = load_calibration(f)
        cams = tuple(
            c
            for n, c in sorted(calib.cameras.items())
            if n.startswith("00_") and (c.width, c.height) == (1920, 1080)
        )
        if cams:
            rigs.append(cams)
    return tuple(rigs)


def panoptic_rig(rng: np.random.Generator, num_views: int) -> list[Camera] | None:
    """`num_views` distinct random HD cameras of a random Panoptic rig, or None if no data."""
    rigs = panoptic_hd_rigs()
    if not rigs:
        return None
    rig = rigs[int(rng.integers(len(rigs)))]
    idx = rng.choice(len(rig), size=min(num_views, len(rig)), replace=False)
    return [rig[i] for i in idx]


def rotate_rig_z(cameras: Sequence[Camera], angle: float, pivot: Sequence[float]) -> list[Camera]:
    """The rig rotated by `angle` about the vertical axis through `pivot` (x, y)."""
    c, s = np.cos(angle), np.sin(angle)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    p = np.array([pivot[0], pivot[1], 0.0])
    out = []
    for cam in cameras:
        # X' = Rz (X - p) + p  =>  x_cam = R X + t = R Rz^T (X' - p) + R p + t
        R = cam.R @ Rz.T
        t = cam.t + cam.R @ p - R @ p
        out.append(Camera(cam.name, cam.K, cam.dist, R, t, cam.width, cam.height))
    return out
