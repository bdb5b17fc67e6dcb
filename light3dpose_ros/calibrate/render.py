"""Board views rendered through our Camera model (distortion included): the ground truth of the
calibration tests and benchmarks.

Every output pixel is traced back exactly: its (supersampled) position is undistorted with the
camera's plumb_bob model, the ray meets the board plane, and the printed sheet's image is
sampled there; so the corners of a rendered view lie where `Camera.project` puts them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..geometry import Camera
from .board import Board

PX_PER_SQUARE = 120  # resolution of the printed sheet's image
SUPERSAMPLE = 2  # samples per pixel along each axis (box-filtered)
BACKGROUND = 90  # grey beyond the sheet
MARGIN_SQUARES = 0.6  # white paper around the squares


@dataclass
class BoardRenderer:
    """Renders `board` into the views of cameras (per-camera ray tables are cached)."""

    board: Board
    noise: float = 1.5  # grey levels, Gaussian
    _rays: dict[str, np.ndarray] = field(default_factory=dict)
    _sheet: np.ndarray | None = None

    def _camera_rays(self, cam: Camera) -> np.ndarray:
        """Undistorted normalized coordinates (float32, (N, 1, 2)) of the supersampled pixels."""
        if cam.name not in self._rays:
            s = SUPERSAMPLE
            v, u = np.mgrid[0 : cam.height * s, 0 : cam.width * s].astype(np.float64)
            uv = np.stack([(u + 0.5) / s - 0.5, (v + 0.5) / s - 0.5], -1).reshape(-1, 1, 2)
            xy = cv2.undistortPointsIter(
                uv,
                cam.K,
                cam.dist,
                None,
                None,  # type: ignore[call-overload]
                (3, 50, 1e-10),
            )
            self._rays[cam.name] = np.asarray(xy, np.float32).reshape(-1, 1, 2)
        return self._rays[cam.name]

    def sheet(self) -> np.ndarray:
        """The printed sheet: the squares with a white margin (float32 grey)."""
        if self._sheet is None:
            m = int(round(MARGIN_SQUARES * PX_PER_SQUARE))
            img = self.board.image(PX_PER_SQUARE)
            self._sheet = cv2.copyMakeBorder(img, m, m, m, m, cv2.BORDER_CONSTANT, value=255).astype(
                np.float32
            )
        return self._sheet

    def render(
        self, cam: Camera, R_cb: np.ndarray, t_cb: np.ndarray, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Grey uint8 image of camera `cam` seeing the board at pose (R_cb, t_cb):
        x_cam = R_cb @ X_board + t_cb (X_board in the board frame of board.py)."""
        xy = self._camera_rays(cam)
        # board plane (x, y, 1) -> normalized camera coordinates * depth: [r1 r2 t]; inverted,
        # its third row is 1 / depth, negative where the ray meets the plane behind the camera
        Hb = np.linalg.inv(np.c_[R_cb[:, 0], R_cb[:, 1], t_cb])
        ppm = PX_PER_SQUARE / self.board.square_size
        off = self.board.corner0[:2] * ppm + MARGIN_SQUARES * PX_PER_SQUARE - 0.5
        S = np.array([[ppm, 0.0, off[0]], [0.0, ppm, off[1]], [0.0, 0.0, 1.0]])
        sheet_xy = cv2.perspectiveTransform(xy, S @ Hb).reshape(-1, 2)
        behind = (Hb[2, 0] * xy[:, 0, 0] + Hb[2, 1] * xy[:, 0, 1] + Hb[2, 2]) <= 0
        sheet_xy[behind] = -1e4
        ss = SUPERSAMPLE
        mapx = sheet_xy[:, 0].reshape(cam.height * ss, cam.width * ss)
        mapy = sheet_xy[:, 1].reshape(cam.height * ss, cam.width * ss)
        big = cv2.remap(
            self.sheet(), mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=BACKGROUND
        )
        img = cv2.resize(big, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
        if rng is not None and self.noise > 0:
            img = img + rng.normal(0.0, self.noise, img.shape)
        return np.clip(np.round(img), 0, 255).astype(np.uint8)


@dataclass
class BoardScene:
    """A synthetic board session: true cameras, true board poses (world <- board), images."""

    cameras: list[Camera]
    poses: list[tuple[np.ndarray, np.ndarray]]
    images: dict[tuple[str, int], np.ndarray]


def _held_board(rng: np.random.Generator, board: Board, cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """A board held up 1-1.8 m in front of `cam`, somewhere in its image, its face turned to
    the camera +- 40 deg (world <- board R, t)."""
    uv = rng.uniform([0.2 * cam.width, 0.2 * cam.height], [0.8 * cam.width, 0.8 * cam.height])
    ray = np.linalg.inv(cam.K) @ np.r_[uv, 1.0]
    centre = cam.R.T @ (ray / np.linalg.norm(ray) * rng.uniform(1.0, 1.8) - cam.t)
    n = cam.center - centre
    n /= np.linalg.norm(n)
    tilt = rng.normal(0.0, 0.4, 3)
    n = n + tilt - (tilt @ n) * n
    n /= np.linalg.norm(n)
    z = -n  # board z points into the face
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    roll = rng.uniform(-0.6, 0.6)
    y = np.cross(z, x)
    x, y = np.cos(roll) * x + np.sin(roll) * y, -np.sin(roll) * x + np.cos(roll) * y
    R = np.stack([x, y, z], axis=1)
    w, h = (board.inner[0] - 1) * board.square_size, (board.inner[1] - 1) * board.square_size
    return R, centre - R @ np.array([w / 2, h / 2, 0.0])


def board_scene(rng: np.random.Generator, board: Board, cameras: list[Camera], frames: int) -> BoardScene:
    """Frame 0: the board lying face up at the world origin (world = that board's frame:
    origin at corner 0, z up); frames 1..: the board held up in front of each camera in turn."""
    from .rig import FACE_OUT

    renderer = BoardRenderer(board)
    poses = [(FACE_OUT.copy(), np.zeros(3))]
    for f in range(frames - 1):
        poses.append(_held_board(rng, board, cameras[f % len(cameras)]))
    images = {}
    for f, (R_wb, t_wb) in enumerate(poses):
        for cam in cameras:
            R_cb, t_cb = cam.R @ R_wb, cam.R @ t_wb + cam.t
            normal_cam = R_cb[:, 2]  # into the face, camera frame
            if normal_cam @ (R_cb @ np.zeros(3) + t_cb) <= 0:
                continue  # the camera sees the back of the sheet
            images[cam.name, f] = renderer.render(cam, R_cb, t_cb, rng)
    return BoardScene(cameras, poses, images)


@dataclass
class PeopleScene:
    """Synthetic walkers seen by a rig: true joints (F, P, 14, 3) and per frame the 2D
    detections, camera -> list of CMU14 (14, 3) x, y, score (NaN = missed)."""

    cameras: list[Camera]
    joints: np.ndarray
    detections: list[dict[str, list[np.ndarray]]]
    heights: list[float]  # the walkers' standing heights (metres)

    def jsonl_lines(self, stamp0_ns: int = 0, period_ns: int = 200_000_000) -> list[str]:
        """The detections as lift's input lines (layout cmu14, score 0 = missing)."""
        import json

        lines = []
        for f, views in enumerate(self.detections):
            out = {}
            for cam, people in views.items():
                out[cam] = [
                    {
                        "layout": "cmu14",
                        "keypoints": [
                            [0.0, 0.0, 0.0]
                            if not np.all(np.isfinite(k))
                            else [float(k[0]), float(k[1]), float(k[2])]
                            for k in p
                        ],
                    }
                    for p in people
                ]
            lines.append(json.dumps({"stamp_ns": stamp0_ns + f * period_ns, "views": out}))
        return lines


def walkers_scene(
    rng: np.random.Generator,
    cameras: list[Camera],
    frames: int,
    people: int = 3,
    noise_px: float = 3.0,
    miss: float = 0.10,
    false_rate: float = 0.05,
    fps: float = 5.0,
) -> PeopleScene:
    """`people` walkers (synth/walkers.py) crossing a 5 x 5 m room; each camera reports every
    joint in its image with Gaussian noise of `noise_px` (per axis), misses `miss` of them,
    and adds false detections (a person somewhere else) at `false_rate` of its real ones."""
    from ..synth.walkers import Walker

    walkers = []
    for _ in range(people):
        pts = [tuple(rng.uniform(-2.5, 2.5, 2)) for _ in range(6)]
        walkers.append(
            Walker(
                pts,
                speed=float(rng.uniform(0.9, 1.4)),
                height=float(rng.uniform(1.6, 1.9)),
                phase0=float(rng.uniform(0, 6.3)),
            )
        )
    joints = np.stack([np.stack([w.joints(f / fps) for w in walkers]) for f in range(frames)])
    dets: list[dict[str, list[np.ndarray]]] = []
    for f in range(frames):
        views: dict[str, list[np.ndarray]] = {}
        for cam in cameras:
            found = []
            for p in range(people):
                uv, front = cam.project(joints[f, p])
                ok = front & cam.in_image(np.nan_to_num(uv, nan=-1e9)) & (rng.random(14) >= miss)
                if ok.sum() < 4:
                    continue
                kp = np.full((14, 3), np.nan)
                kp[ok, :2] = uv[ok] + rng.normal(0.0, noise_px, (int(ok.sum()), 2))
                kp[ok, 2] = rng.uniform(0.5, 1.0, int(ok.sum()))
                found.append(kp)
            for _ in range(int(rng.poisson(false_rate * max(len(found), 1)))):
                ghost = Walker([tuple(rng.uniform(-4, 4, 2)), tuple(rng.uniform(-4, 4, 2))])
                uv, front = cam.project(ghost.joints(float(rng.uniform(0, 3))))
                ok = front & cam.in_image(np.nan_to_num(uv, nan=-1e9))
                if ok.sum() >= 6:
                    kp = np.full((14, 3), np.nan)
                    kp[ok, :2] = uv[ok]
                    kp[ok, 2] = rng.uniform(0.3, 0.9, int(ok.sum()))
                    found.append(kp)
            rng.shuffle(found)
            views[cam.name] = found
        dets.append(views)
    return PeopleScene(list(cameras), joints, dets, [w.height for w in walkers])


# --- rigs and scores shared by the tests and bench/bench_calibrate.py ----------------------------


def board_rig(rng: np.random.Generator, size: tuple[int, int] = (960, 720)) -> list[Camera]:
    """4 cameras on a 150 deg arc 2 m from the middle, each with its own lens distortion."""
    from ..geometry import look_at

    cams = []
    for i, az in enumerate(np.radians([-70, -25, 20, 65])):
        eye = np.array([2.0 * np.sin(az), -2.0 * np.cos(az), rng.uniform(1.5, 2.1)])
        R, t = look_at(eye, [0.0, 0.0, 0.6])
        f = rng.uniform(0.84, 0.97) * size[0]
        K = np.array(
            [
                [f, 0, size[0] / 2 + rng.normal(0, 8)],
                [0, f * 1.002, size[1] / 2 + rng.normal(0, 8)],
                [0, 0, 1],
            ]
        )
        dist = np.array(
            [rng.uniform(-0.2, -0.05), rng.uniform(0, 0.08), rng.normal(0, 1e-3), rng.normal(0, 1e-3), 0.0]
        )
        cams.append(Camera(f"cam{i}", K, dist, R, t, *size))
    return cams


def people_rig(rng: np.random.Generator, n: int) -> list[Camera]:
    """n 1280x720 cameras around a room, 5-6.5 m from its middle, 2-3 m high."""
    from ..geometry import look_at

    cams = []
    for i in range(n):
        az, r = 2 * np.pi * i / n + rng.normal(0, 0.2), rng.uniform(5.0, 6.5)
        R, t = look_at(
            [r * np.cos(az), r * np.sin(az), rng.uniform(2.0, 3.0)],
            [rng.normal(0, 0.5), rng.normal(0, 0.5), 0.9],
        )
        f = rng.uniform(900, 1100)
        K = np.array([[f, 0, 640], [0, f, 360], [0, 0, 1.0]])
        cams.append(Camera(f"c{i}", K, np.array([-0.05, 0.01, 0, 0, 0]), R, t, 1280, 720))
    return cams


def perturbed(rng: np.random.Generator, cam: Camera, deg: float, metres: float) -> Camera:
    """The camera turned by `deg` about a random axis and moved `metres` in a random direction."""
    from .rig import rodrigues

    axis, move = rng.normal(size=3), rng.normal(size=3)
    R = rodrigues((np.radians(deg) * axis / np.linalg.norm(axis))[None])[0] @ cam.R
    centre = cam.center + metres * move / np.linalg.norm(move)
    return Camera(cam.name, cam.K, cam.dist, R, -R @ centre, cam.width, cam.height)


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))))


def similarity(est: list[Camera], true: list[Camera]) -> tuple[float, np.ndarray, np.ndarray]:
    """The similarity X_true = s Q X_est + d that best maps the estimated camera centres onto
    the true ones (Umeyama): s, Q, d."""
    A, B = np.array([e.center for e in est]), np.array([c.center for c in true])
    A0, B0 = A - A.mean(0), B - B.mean(0)
    U, S, Vt = np.linalg.svd(B0.T @ A0)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    Q = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / np.sum(A0**2))
    return s, Q, B.mean(0) - s * Q @ A.mean(0)


def similarity_errors(est: list[Camera], true: list[Camera]) -> tuple[float, float, float]:
    """Largest centre (m) and rotation (deg) error after the best similarity (Umeyama) of the
    estimated centres onto the true ones, and its scale."""
    s, Q, d = similarity(est, true)
    centre = max(float(np.linalg.norm(s * Q @ e.center + d - c.center)) for e, c in zip(est, true))
    rot = max(_angle_deg(e.R @ Q.T, c.R) for e, c in zip(est, true))
    return centre, rot, s


def relative_errors(est: list[Camera], true: list[Camera]) -> tuple[float, float]:
    """Largest error of the cameras' poses relative to each other: rotation (deg) and the
    position of one camera seen from another (m); independent of the world frame."""
    rot, pos = 0.0, 0.0
    for i in range(len(true)):
        for j in range(len(true)):
            if i == j:
                continue
            rot = max(rot, _angle_deg(est[i].R @ est[j].R.T, true[i].R @ true[j].R.T))
            pos = max(
                pos,
                float(
                    np.linalg.norm(
                        est[i].R @ (est[j].center - est[i].center)
                        - true[i].R @ (true[j].center - true[i].center)
                    )
                ),
            )
    return rot, pos
