"""A rig from board views: intrinsics, extrinsics chained over shared views, one bundle
adjustment, and the world frame put on one of the boards.

1. Intrinsics per camera by `cv2.calibrateCamera` on its own views (plumb_bob k1 k2 p1 p2 k3),
   unless given.
2. Every view's board pose by `cv2.solvePnP` (IPPE, planar), refined by Levenberg-Marquardt.
3. Cameras chained over a maximum spanning tree of the pairs that saw the board at the same
   instant; each pair's relative pose is the consensus of its shared views (the views that
   agree within 2 deg / 3 % of the distance, averaged), so one bad detection cannot break it.
4. One bundle adjustment of all camera and board poses and the intrinsics computed in 1 (given
   intrinsics only with `refine_intrinsics`: they are trusted): Huber loss of 1 px, sparse
   Levenberg-Marquardt (lm.py); corners off by more than max(1 px, 5 x the robust
   spread) are dropped (and counted) and it is solved once more.
5. World frame on the board of one frame: origin at its corner 0, x along its first squares'
   axis, z out of its printed face, shifted down by `world_height` (so z = 0 is the floor
   under a board lying on a table).

A chessboard is symmetric under a half turn, and OpenCV may number its corners from either
end; each view's numbering is chosen to agree with the chained rig (3), so mixed numberings
are fine. The world frame of a chessboard starts at whichever end the chosen frame's
reference view numbered first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial

import cv2
import numpy as np

from ..calib.rig import Calibration
from ..geometry import Camera, plumb_bob
from .board import Board, Detection
from .lm import Pattern, robust_lm

MIN_INTRINSIC_VIEWS = 4
"""Fewest board views of a camera from which its intrinsics are computed."""
MAX_INTRINSIC_VIEWS = 60
"""calibrateCamera on more views than this uses an even subset (time grows fast; accuracy not)."""
HUBER_PX = 1.0
RMS_WARN_PX = 1.0
FEW_SHARED = 3
"""A camera sharing fewer views with the others is called weakly connected."""
FACE_OUT = np.diag([1.0, -1.0, -1.0])
"""Board frame -> world frame axes: x stays, z out of the printed face (board z points in)."""


class RigError(ValueError):
    """Views from which no rig follows (the message names the cameras and the cause)."""


@dataclass
class Views:
    """Board detections per (camera, frame); `sizes` = image (width, height) per camera;
    `images` = images looked at per camera (for the messages)."""

    cameras: list[str]
    frames: list[str]
    sizes: dict[str, tuple[int, int]]
    detections: dict[tuple[str, str], Detection]
    images: dict[str, int] = field(default_factory=dict)


@dataclass
class CameraReport:
    name: str
    views: int
    corners: int
    intrinsics_rms: float | None  # calibrateCamera's RMS; None: given intrinsics
    rms_before: float
    rms_after: float
    max_error: float
    dropped: int  # corners left out as outliers
    shared: int  # views shared with at least one other camera


@dataclass
class RigResult:
    calibration: Calibration
    reports: list[CameraReport]
    board_poses: dict[str, tuple[np.ndarray, np.ndarray]]  # frame -> world<-board R, t
    world_frame: str
    warnings: list[str]


# --- small SE(3) helpers ------------------------------------------------------------------------


def _T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, np.ravel(t)
    return T


def _inv(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    return _T(R.T, -R.T @ t)


def _angle_deg(R: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def _mean_rotation(Rs: list[np.ndarray]) -> np.ndarray:
    u, _, vt = np.linalg.svd(np.mean(Rs, axis=0))
    R = u @ vt
    if np.linalg.det(R) < 0:
        u[:, -1] *= -1
        R = u @ vt
    return R


def rodrigues(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) -> matrices (N, 3, 3)."""
    theta = np.linalg.norm(r, axis=1)[:, None, None]
    small = theta < 1e-12
    k = r / np.where(small[:, :, 0], 1.0, theta[:, :, 0])
    Kx = np.zeros((len(r), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    Kx = Kx - Kx.transpose(0, 2, 1)
    s, c = np.sin(theta), np.cos(theta)
    return np.eye(3)[None] + s * Kx + (1 - c) * (Kx @ Kx)


def rotvec(R: np.ndarray) -> np.ndarray:
    return np.asarray(cv2.Rodrigues(np.asarray(R, np.float64))[0]).ravel()


def project_points(Xc: np.ndarray, intr: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) with per-point intrinsics (N, 9: fx fy cx cy k1 k2 p1 p2 k3)
    -> pixels (N, 2), OpenCV's plumb_bob model (geometry.plumb_bob)."""
    z = np.where(np.abs(Xc[:, 2]) < 1e-9, 1e-9, Xc[:, 2])
    x, y = Xc[:, 0] / z, Xc[:, 1] / z
    fx, fy, cx, cy, k1, k2, p1, p2, k3 = intr.T
    xd, yd, _ = plumb_bob(x, y, k1, k2, p1, p2, k3)
    return np.stack([fx * xd + cx, fy * yd + cy], axis=1)


def _intr_vector(cam: Camera) -> np.ndarray:
    K, d = cam.K, cam.dist
    return np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], d[0], d[1], d[2], d[3], d[4]])


def _intr_camera(
    name: str, v: np.ndarray, size: tuple[int, int], R: np.ndarray | None = None, t: np.ndarray | None = None
) -> Camera:
    R = np.eye(3) if R is None else R
    t = np.zeros(3) if t is None else t
    K = np.array([[v[0], 0.0, v[2]], [0.0, v[1], v[3]], [0.0, 0.0, 1.0]])
    return Camera(name, K, np.asarray(v[4:9]), R, t, size[0], size[1])


# --- 1. intrinsics ------------------------------------------------------------------------------


def calibrate_intrinsics(
    board: Board, views: Views, name: str, free_k3: bool = False
) -> tuple[Camera, float]:
    """One camera's K and distortion from its views (calibrateCamera); returns it and the RMS.

    k3 stays 0 unless `free_k3` (as ROS camera_calibration's default: a free k3 trades off
    against the focal length on views that do not reach the image corners). Corners more than
    4 x the RMS (at least 1 px) off are dropped once and the camera solved again."""
    keys = [(name, f) for f in views.frames if (name, f) in views.detections]
    # 4 points of a plane fix a homography but nothing more: a view must add constraints
    keys = [k for k in keys if len(views.detections[k].ids) >= 8]
    if len(keys) < MIN_INTRINSIC_VIEWS:
        raise RigError(
            f"camera {name!r}: only {len(keys)} usable view(s) of the board (8 or more "
            f"corners); its intrinsics need at least {MIN_INTRINSIC_VIEWS}, better 15 "
            "over the whole image at several tilts (or give them with --intrinsics)"
        )
    if len(keys) > MAX_INTRINSIC_VIEWS:
        keys = [keys[i] for i in np.linspace(0, len(keys) - 1, MAX_INTRINSIC_VIEWS).round().astype(int)]
    obj = board.object_points()
    objs = [obj[views.detections[k].ids].astype(np.float32) for k in keys]
    imgs = [views.detections[k].corners.astype(np.float32).reshape(-1, 1, 2) for k in keys]
    w, h = views.sizes[name]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    flags = 0 if free_k3 else cv2.CALIB_FIX_K3
    for attempt in range(2):
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            objs, imgs, (w, h), None, None, flags=flags, criteria=criteria
        )
        if attempt:
            break
        limit = max(1.0, 4.0 * rms)
        kept_o, kept_i = [], []
        for o, i, r, t in zip(objs, imgs, rvecs, tvecs):
            uv = cv2.projectPoints(o, r, t, K, dist)[0].reshape(-1, 2)
            ok = np.linalg.norm(uv - i.reshape(-1, 2), axis=1) <= limit
            if ok.sum() >= 8:
                kept_o.append(o[ok])
                kept_i.append(i[ok])
        if sum(len(o) for o in kept_o) == sum(len(o) for o in objs):
            break
        objs, imgs = kept_o, kept_i
    return _intr_camera(name, np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], np.ravel(dist)[:5]], (w, h)), float(
        rms
    )


# --- 2. board poses per view --------------------------------------------------------------------


def _pnp(cam: Camera, obj: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """camera <- board (4x4) of one view."""
    ok, rvec, tvec = cv2.solvePnP(obj, uv, cam.K, cam.dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, uv, cam.K, cam.dist, flags=cv2.SOLVEPNP_ITERATIVE)
    rvec, tvec = cv2.solvePnPRefineLM(obj, uv, cam.K, cam.dist, rvec, tvec)
    return _T(cv2.Rodrigues(rvec)[0], tvec)


def _half_turn(board: Board) -> np.ndarray:
    """board <- board numbered from the other end (a half turn about the grid's centre)."""
    nx, ny = board.inner
    return _T(
        np.diag([-1.0, -1.0, 1.0]),
        np.array([(nx - 1) * board.square_size, (ny - 1) * board.square_size, 0.0]),
    )


# --- 3. chaining --------------------------------------------------------------------------------


def _consensus(cands: list[np.ndarray]) -> tuple[np.ndarray, int]:
    """The relative pose most candidates agree with (2 deg, 3 % + 1 cm), averaged; + count."""
    best: list[int] = []
    for a in cands:
        tol = 0.03 * np.linalg.norm(a[:3, 3]) + 0.01
        near = [
            i
            for i, b in enumerate(cands)
            if _angle_deg(a[:3, :3].T @ b[:3, :3]) < 2.0 and np.linalg.norm(a[:3, 3] - b[:3, 3]) < tol
        ]
        if len(near) > len(best):
            best = near
    R = _mean_rotation([cands[i][:3, :3] for i in best])
    t = np.mean([cands[i][:3, 3] for i in best], axis=0)
    return _T(R, t), len(best)


def _groups(cameras: list[str], edges: dict[tuple[str, str], int]) -> list[list[str]]:
    parent = {c: c for c in cameras}

    def find(c: str) -> str:
        while parent[c] != c:
            parent[c] = parent[parent[c]]
            c = parent[c]
        return c

    for a, b in edges:
        parent[find(a)] = find(b)
    out: dict[str, list[str]] = {}
    for c in cameras:
        out.setdefault(find(c), []).append(c)
    return sorted(out.values(), key=lambda g: (-len(g), g))


def chain_cameras(
    board: Board, views: Views, pnp: dict[tuple[str, str], np.ndarray], root: str
) -> dict[str, np.ndarray]:
    """camera <- root-camera (4x4) of every camera, over the pairs with shared views."""
    G = _half_turn(board) if board.kind == "chessboard" else None
    cams = views.cameras
    rel: dict[tuple[str, str], tuple[np.ndarray, int]] = {}
    for i, a in enumerate(cams):
        for b in cams[i + 1 :]:
            shared = [f for f in views.frames if (a, f) in pnp and (b, f) in pnp]
            if not shared:
                continue
            cands = [pnp[b, f] @ _inv(pnp[a, f]) for f in shared]  # b <- a
            if G is not None:
                cands += [pnp[b, f] @ G @ _inv(pnp[a, f]) for f in shared]
            rel[a, b] = _consensus(cands)
    groups = _groups(cams, {k: v[1] for k, v in rel.items()})
    if len(groups) > 1:
        desc = " and ".join("{" + ", ".join(g) + "}" for g in groups[:2])
        more = f" (and {len(groups) - 2} more group(s))" if len(groups) > 2 else ""
        raise RigError(
            f"the cameras fall into groups that never saw the board at the same "
            f"instant: {desc}{more}; record views in which a camera of each group "
            "sees the board together"
        )
    poses = {root: np.eye(4)}
    while len(poses) < len(cams):  # Prim: the strongest edge out of the posed set
        best = None
        for (a, b), (T, n) in rel.items():
            if (a in poses) != (b in poses) and (best is None or n > best[2]):
                best = (a, b, n, T)
        assert best is not None
        a, b, _, T = best
        if a in poses:
            poses[b] = T @ poses[a]
        else:
            poses[a] = _inv(T) @ poses[b]
    return poses


# --- 4. bundle adjustment -----------------------------------------------------------------------


@dataclass
class _Problem:
    cams: list[str]
    frames: list[str]
    cam_idx: np.ndarray  # (M,) per corner
    frame_idx: np.ndarray  # (M,)
    obj: np.ndarray  # (M, 3) board frame
    uv: np.ndarray  # (M, 2)
    fixed: int  # the camera whose pose is held (the gauge)
    n_intr: int  # intrinsics refined per camera: 0, 8 (k3 held) or 9
    slot: np.ndarray  # (C,) index of each camera's refined intrinsics, -1: held

    def unpack(self, x: np.ndarray, intr0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        C, F = len(self.cams), len(self.frames)
        cam = np.insert(x[: 6 * (C - 1)].reshape(C - 1, 6), self.fixed, 0.0, axis=0)
        fr = x[6 * (C - 1) : 6 * (C - 1) + 6 * F].reshape(F, 6)
        intr = intr0.copy()
        if self.n_intr:  # fx fy cx cy as changes in units of the focal length: well scaled
            free = self.slot >= 0
            delta = x[6 * (C - 1) + 6 * F :].reshape(-1, self.n_intr)
            intr[free, :4] += delta[:, :4] * intr0[free, :1]
            intr[free, 4 : self.n_intr] = delta[:, 4:]
        return cam, fr, intr

    def residuals(self, x: np.ndarray, intr0: np.ndarray) -> np.ndarray:
        cam, fr, intr = self.unpack(x, intr0)
        Rc, Rf = rodrigues(cam[:, :3]), rodrigues(fr[:, :3])
        Xw = np.einsum("mij,mj->mi", Rf[self.frame_idx], self.obj) + fr[self.frame_idx, 3:]
        Xc = np.einsum("mij,mj->mi", Rc[self.cam_idx], Xw) + cam[self.cam_idx, 3:]
        return (project_points(Xc, intr[self.cam_idx]) - self.uv).ravel()

    def pattern(self) -> Pattern:
        """Each residual depends on its camera's pose, its board's pose (and its camera's
        intrinsics); columns of one parameter of different cameras (or boards) share no row."""
        C, F, M = len(self.cams), len(self.frames), len(self.cam_idx)
        n_free = int(np.sum(self.slot >= 0)) if self.n_intr else 0
        n = 6 * (C - 1) + 6 * F + self.n_intr * n_free
        free = self.cam_idx != self.fixed
        ci = self.cam_idx - (self.cam_idx > self.fixed)
        blocks = [
            (np.flatnonzero(free), 6 * ci[free], 6),
            (np.arange(M), 6 * (C - 1) + 6 * self.frame_idx, 6),
        ]
        groups = np.r_[
            np.tile(np.arange(6), C - 1),
            6 + np.tile(np.arange(6), F),
            12 + np.tile(np.arange(self.n_intr), n_free),
        ].astype(int)
        if self.n_intr:
            slot = self.slot[self.cam_idx]
            blocks.append(
                (np.flatnonzero(slot >= 0), 6 * (C - 1) + 6 * F + self.n_intr * slot[slot >= 0], self.n_intr)
            )
        rows, cols = [], []
        for m, start, width in blocks:
            for k in range(2):
                for j in range(width):
                    rows.append(2 * m + k)
                    cols.append(start + j)
        return Pattern(np.concatenate(rows), np.concatenate(cols), groups, (2 * M, n))


def _solve(prob: _Problem, x0: np.ndarray, intr0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bundle adjustment (Huber), then once more without the corners off by more than
    max(1 px, 5 x the robust spread): returns the parameters and the dropped corners (M,)."""
    dropped = np.zeros(len(prob.cam_idx), bool)
    x = x0
    for _ in range(2):
        sub = _Problem(
            prob.cams,
            prob.frames,
            prob.cam_idx[~dropped],
            prob.frame_idx[~dropped],
            prob.obj[~dropped],
            prob.uv[~dropped],
            prob.fixed,
            prob.n_intr,
            prob.slot,
        )
        x = robust_lm(partial(sub.residuals, intr0=intr0), x, sub.pattern(), HUBER_PX).x
        err = np.linalg.norm(prob.residuals(x, intr0).reshape(-1, 2), axis=1)
        spread = 1.4826 * float(np.median(err[~dropped]))
        bad = err > max(1.0, 5.0 * spread)
        if not np.any(bad & ~dropped):
            break
        dropped |= bad
    return x, dropped


def _per_camera(res: np.ndarray, cam_idx: np.ndarray, C: int) -> tuple[np.ndarray, np.ndarray]:
    err = np.linalg.norm(res.reshape(-1, 2), axis=1)
    rms = np.array(
        [
            math.sqrt(float(np.mean(err[cam_idx == c] ** 2))) if np.any(cam_idx == c) else math.nan
            for c in range(C)
        ]
    )
    mx = np.array([float(err[cam_idx == c].max()) if np.any(cam_idx == c) else math.nan for c in range(C)])
    return rms, mx


# --- the whole run ------------------------------------------------------------------------------


def _frame_key(views: Views, world_frame: str | None, seen: dict[str, list[str]]) -> str:
    if world_frame is None:  # seen by the most cameras; ties: the most corners, then the first
        return max(
            views.frames,
            key=lambda f: (
                len(seen.get(f, [])),
                sum(len(views.detections[c, f].ids) for c in seen.get(f, [])),
                -views.frames.index(f),
            ),
        )
    matches = [
        f
        for f in views.frames
        if f == world_frame or (f.isdigit() and world_frame.isdigit() and int(f) == int(world_frame))
    ]
    if not matches:
        raise RigError(
            f"--world-frame {world_frame}: no such frame (frames {views.frames[0]} .. {views.frames[-1]})"
        )
    if not seen.get(matches[0]):
        raise RigError(f"--world-frame {world_frame}: no camera found the board in that frame")
    return matches[0]


def calibrate_rig(
    board: Board,
    views: Views,
    intrinsics: dict[str, Camera] | None = None,
    refine_intrinsics: bool = False,
    world_frame: str | None = None,
    world_height: float = 0.0,
    free_k3: bool = False,
) -> RigResult:
    """The rig from board detections; see the module doc. Intrinsics computed here are refined
    in the bundle adjustment; given ones (`intrinsics`, by camera) are held unless
    `refine_intrinsics`."""
    total = len(views.frames)
    found = {c: [f for f in views.frames if (c, f) in views.detections] for c in views.cameras}
    if not any(found.values()):
        raise RigError(
            f"the board was never found in any of the {sum(views.images.values()) or total} "
            f"image(s): check the board settings ({board.describe()})"
            + (
                "; a ChArUco board printed by OpenCV < 4.6 or other tools with an even "
                "number of rows may need --legacy-pattern"
                if board.kind == "charuco"
                else "; --squares counts squares, not inner corners"
            )
        )
    never = [c for c, fs in found.items() if not fs]
    if never:
        raise RigError(
            f"camera(s) {', '.join(never)} never saw the board (in "
            f"{', '.join(str(views.images.get(c, total)) for c in never)} image(s)); "
            f"the board was found by {', '.join(c for c in views.cameras if found[c])}"
        )
    cams: dict[str, Camera] = {}
    intr_rms: dict[str, float | None] = {}
    for c in views.cameras:
        if intrinsics and c in intrinsics:
            given = intrinsics[c]
            if (given.width, given.height) != views.sizes[c]:
                raise RigError(
                    f"camera {c!r}: the given intrinsics are for {given.width}x"
                    f"{given.height} images, the images are {views.sizes[c][0]}x"
                    f"{views.sizes[c][1]}"
                )
            cams[c], intr_rms[c] = given, None
        else:
            cams[c], intr_rms[c] = calibrate_intrinsics(board, views, c, free_k3)
    obj = board.object_points()
    pnp = {
        (c, f): _pnp(cams[c], obj[views.detections[c, f].ids], views.detections[c, f].corners)
        for c in views.cameras
        for f in found[c]
    }
    root = max(views.cameras, key=lambda c: (len(found[c]), -views.cameras.index(c)))
    cam_T = chain_cameras(board, views, pnp, root)  # camera <- root camera
    # board poses (root-camera frame) from the view with the most corners; chessboard views
    # numbered from the other end are turned round to agree with it
    G = _half_turn(board)
    seen = {f: [c for c in views.cameras if (c, f) in pnp] for f in views.frames}
    frames = [f for f in views.frames if seen[f]]
    board_T: dict[str, np.ndarray] = {}
    dets = dict(views.detections)
    for f in frames:
        ref = max(seen[f], key=lambda c: len(views.detections[c, f].ids))
        board_T[f] = _inv(cam_T[ref]) @ pnp[ref, f]
        if board.kind != "chessboard":
            continue
        for c in seen[f]:
            pred = cam_T[c] @ board_T[f]
            if _angle_deg(pred[:3, :3].T @ (pnp[c, f] @ G)[:3, :3]) < _angle_deg(
                pred[:3, :3].T @ pnp[c, f][:3, :3]
            ):
                d = views.detections[c, f]
                dets[c, f] = Detection(board.num_corners - 1 - d.ids, d.corners)
    cam_list = views.cameras
    refined = [c for c in cam_list if intr_rms[c] is not None or refine_intrinsics]
    slot = np.array([refined.index(c) if c in refined else -1 for c in cam_list])
    keys = [(c, f) for f in frames for c in seen[f]]
    cam_idx = np.concatenate([np.full(len(dets[k].ids), cam_list.index(k[0])) for k in keys])
    frame_idx = np.concatenate([np.full(len(dets[k].ids), frames.index(k[1])) for k in keys])
    prob = _Problem(
        cam_list,
        frames,
        cam_idx,
        frame_idx,
        np.concatenate([obj[dets[k].ids] for k in keys]),
        np.concatenate([dets[k].corners for k in keys]),
        cam_list.index(root),
        9 if free_k3 else 8,
        slot,
    )
    intr0 = np.stack([_intr_vector(cams[c]) for c in cam_list])
    x0 = np.concatenate(
        [np.r_[rotvec(cam_T[c][:3, :3]), cam_T[c][:3, 3]] for c in cam_list if c != root]
        + [np.r_[rotvec(board_T[f][:3, :3]), board_T[f][:3, 3]] for f in frames]
        + [np.c_[np.zeros((int(np.sum(slot >= 0)), 4)), intr0[slot >= 0, 4 : prob.n_intr]].ravel()]
    )
    before, _ = _per_camera(prob.residuals(x0, intr0), cam_idx, len(cam_list))
    x, dropped = _solve(prob, x0, intr0)
    keep = ~dropped
    after, worst = _per_camera(
        prob.residuals(x, intr0).reshape(-1, 2)[keep].ravel(), cam_idx[keep], len(cam_list)
    )
    n_dropped = np.bincount(cam_idx[dropped], minlength=len(cam_list))
    cam_idx = cam_idx[keep]
    cam_p, fr_p, intr = prob.unpack(x, intr0)
    Rc, Rf = rodrigues(cam_p[:, :3]), rodrigues(fr_p[:, :3])
    # 5. world frame: X_world = A_R X_root + A_t
    key = _frame_key(views, world_frame, seen)
    fi = frames.index(key)
    A_R = FACE_OUT @ Rf[fi].T
    A_t = -A_R @ fr_p[fi, 3:] + np.array([0.0, 0.0, world_height])
    out: dict[str, Camera] = {}
    for i, c in enumerate(cam_list):
        R = Rc[i] @ A_R.T
        out[c] = _intr_camera(c, intr[i], views.sizes[c], R, cam_p[i, 3:] - R @ A_t)
    poses = {f: (A_R @ Rf[i], A_R @ fr_p[i, 3:] + A_t) for i, f in enumerate(frames)}
    reports, warnings = [], []
    for i, c in enumerate(cam_list):
        shared = sum(1 for f in found[c] if len(seen[f]) > 1)
        n_corners = int(np.sum(cam_idx == i))
        reports.append(
            CameraReport(
                c,
                len(found[c]),
                n_corners,
                intr_rms[c],
                float(before[i]),
                float(after[i]),
                float(worst[i]),
                int(n_dropped[i]),
                shared,
            )
        )
        if after[i] > RMS_WARN_PX:
            warnings.append(
                f"camera {c}: reprojection RMS {after[i]:.2f} px is above "
                f"{RMS_WARN_PX:g} px: check its images (blur, a bent board) or try "
                "--refine-intrinsics"
            )
        if shared < FEW_SHARED and len(cam_list) > 1:
            warnings.append(
                f"camera {c}: shares only {shared} view(s) of the board with other "
                f"cameras; its pose rests on them (record more views it shares)"
            )
    calib = Calibration(out, source="calibrate board")
    return RigResult(calib, reports, poses, key, warnings)


def format_report(result: RigResult) -> str:
    """The per-camera table of `calibrate board`."""
    head = (
        f"{'camera':<14} {'views':>5} {'shared':>6} {'corners':>7} {'intr. RMS':>9} "
        f"{'RMS before':>10} {'RMS after':>9} {'max px':>7} {'outliers':>8}"
    )
    lines = [head]
    for r in result.reports:
        intr = "given" if r.intrinsics_rms is None else f"{r.intrinsics_rms:.3f}"
        lines.append(
            f"{r.name:<14} {r.views:>5} {r.shared:>6} {r.corners:>7} {intr:>9} "
            f"{r.rms_before:>10.3f} {r.rms_after:>9.3f} {r.max_error:>7.2f} {r.dropped:>8}"
        )
    lines.append(
        f"world frame: the board of frame {result.world_frame} (origin at its corner 0, z out of its face)"
    )
    return "\n".join(lines)
