"""Extrinsics refined from the people walking in a rig: no board, only their 2D joints.

1. Per instant, people are associated across views with the current rig: the cost of two
   detections in two views is the median symmetric epipolar distance (pixels) of their
   common joints; pairs are merged cheapest first (at most one detection per view in a person,
   and only groups whose every measured pair agrees) up to a threshold that starts loose (a rig
   off by degrees) and tightens as the rig improves.
2. Every joint seen by >= 2 views of a person is triangulated and becomes a variable of one
   bundle adjustment with the camera poses (Huber loss, sparse Levenberg-Marquardt, lm.py);
   one camera is held and one residual holds the farthest camera's distance from it (the
   gauge; people give no scale); observations off by more than max(12 px, 4 x the robust
   spread) are dropped (and counted) and it is solved again.
3. The scale, which people cannot give, is the input rig's (the mean distance of the cameras
   from the held one), or the people's median standing height (`height`).
Rounds of 1-2 repeat with the refined rig (association thresholds ASSOC).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..calib.rig import Calibration
from ..geometry import Camera, distort_and_apply_k, triangulate
from .lm import Pattern, robust_lm
from .rig import rodrigues, rotvec

ASSOC = (0.12, 0.06, 0.03, 0.015)
"""Association threshold of each round: the median epipolar distance as a fraction of the
focal length (120, 60, 30, 15 px at f = 1000 px). A tighter start (0.05 f on two seeds of
four, 0.08 f on one) lost the right pairs of cameras facing each other after a 3 deg bump and
converged elsewhere."""
MIN_COMMON_JOINTS = 5
HUBER_PX = 5.0
OUTLIER_PX = 12.0
NOSE_ANKLE_FRACTION = 0.875
"""Nose to ankle over standing height (anthropometric tables: nose ~0.915, ankle ~0.04)."""
NOSE, ANKLES = 1, (10, 13)
MIN_PEOPLE = 100
MIN_OBSERVATIONS = 300
"""Below these (person-instants, joint observations of a camera) the result is flagged."""


class PeopleError(ValueError):
    """Detections from which the rig cannot be refined (the message says why)."""


@dataclass
class PeopleReport:
    name: str
    observations: int
    rms_before: float  # px, inlier observations, input rig
    rms_after: float
    rotation_deg: float  # change from the input rig
    moved_m: float  # change of the camera centre
    outliers: int


@dataclass
class PeopleResult:
    calibration: Calibration
    reports: list[PeopleReport]
    people: int  # associated person-instants
    points: int  # triangulated joints in the last round
    scale: float  # applied to the refined rig (1 = the solve's own)
    height: float  # median standing height of the people (metres, after scale)
    warnings: list[str]


def _normalized(cam: Camera, uv: np.ndarray) -> np.ndarray:
    """Pixels (..., 2) -> undistorted normalized coordinates (NaN stays NaN)."""
    flat = uv.reshape(-1, 2)
    ok = np.all(np.isfinite(flat), axis=1)
    out = np.full(flat.shape, np.nan)
    if ok.any():
        out[ok] = cv2.undistortPointsIter(
            flat[ok].reshape(-1, 1, 2),
            cam.K,
            cam.dist,
            None,
            None,
            (3, 30, 1e-10),  # type: ignore[call-overload]
        ).reshape(-1, 2)
    return out.reshape(uv.shape)


def _essential(a: Camera, b: Camera) -> np.ndarray:
    R = b.R @ a.R.T
    t = b.t - R @ a.t
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    return tx @ R


def _epipolar_px(E: np.ndarray, xa: np.ndarray, xb: np.ndarray, fa: float, fb: float) -> np.ndarray:
    """Symmetric epipolar distance (px) of normalized points xa (N, 2) in a, xb in b."""
    ha, hb = np.c_[xa, np.ones(len(xa))], np.c_[xb, np.ones(len(xb))]
    la, lb = ha @ E.T, hb @ E  # lines in b (from a) and in a (from b)
    num = np.abs(np.sum(hb * la, axis=1))
    return 0.5 * (fb * num / np.hypot(la[:, 0], la[:, 1]) + fa * num / np.hypot(lb[:, 0], lb[:, 1]))


def associate(cams: list[Camera], xn: list[np.ndarray], threshold: float) -> list[dict[int, int]]:
    """People of one instant: {view index: detection index}, >= 2 views each.

    xn[v]: (P_v, 14, 2) normalized joints of view v's detections (NaN = missing)."""
    edges = []
    costs: dict[tuple[tuple[int, int], tuple[int, int]], float] = {}
    for a in range(len(cams)):
        for b in range(a + 1, len(cams)):
            if not len(xn[a]) or not len(xn[b]):
                continue
            E = _essential(cams[a], cams[b])
            fa, fb = cams[a].K[0, 0], cams[b].K[0, 0]
            for i, pa in enumerate(xn[a]):
                for j, pb in enumerate(xn[b]):
                    ok = np.all(np.isfinite(pa), 1) & np.all(np.isfinite(pb), 1)
                    if ok.sum() < MIN_COMMON_JOINTS:
                        continue
                    cost = float(np.median(_epipolar_px(E, pa[ok], pb[ok], fa, fb)))
                    costs[(a, i), (b, j)] = costs[(b, j), (a, i)] = cost
                    if cost < threshold:
                        edges.append((cost, (a, i), (b, j)))
    edges.sort(key=lambda e: e[0])
    owner: dict[tuple[int, int], int] = {}
    groups: list[dict[int, int]] = []

    def fits(g: dict[int, int], h: dict[int, int]) -> bool:
        """Two groups may merge: no view twice, every measured pair between them agrees."""
        if set(g) & set(h):
            return False
        return all(costs.get(((v, d), (w, e)), 0.0) < threshold for v, d in g.items() for w, e in h.items())

    for _, u, w in edges:
        gu = groups[owner[u]] if u in owner else {u[0]: u[1]}
        gw = groups[owner[w]] if w in owner else {w[0]: w[1]}
        if gu is gw or not fits(gu, gw):
            continue
        if u in owner:
            target = owner[u]
            groups[target].update(gw)
            if w in owner:
                groups[owner[w]] = {}
        elif w in owner:
            target = owner[w]
            groups[target].update(gu)
        else:
            target = len(groups)
            groups.append({**gu, **gw})
        for v, d in groups[target].items():
            owner[v, d] = target
    return [g for g in groups if len(g) >= 2]


@dataclass
class _Obs:
    cam: np.ndarray  # (M,) camera index
    point: np.ndarray  # (M,) point index
    uv: np.ndarray  # (M, 2) pixels


def _build(
    cams: list[Camera], frames: list[dict[int, list[np.ndarray]]], threshold: float
) -> tuple[np.ndarray, _Obs, int, list[np.ndarray]]:
    """Associate every instant, triangulate: points (P, 3), their observations, the number
    of people, and each person's 14 point indices (-1 = not triangulated)."""
    pts: list[np.ndarray] = []
    ouv: list[np.ndarray] = []
    persons: list[np.ndarray] = []
    oc: list[int] = []
    op: list[int] = []
    n_people = 0
    for views in frames:
        dets = [views.get(v, []) for v in range(len(cams))]
        xn = [
            np.stack([_normalized(cams[v], d[:, :2]) for d in dets[v]]) if dets[v] else np.zeros((0, 14, 2))
            for v in range(len(cams))
        ]
        for person in associate(cams, xn, threshold):
            order = sorted(person)
            uv = np.stack([dets[v][person[v]][:, :2] for v in order])  # (V, 14, 2)
            valid = np.all(np.isfinite(uv), axis=-1)
            X = triangulate([cams[v] for v in order], uv, valid)  # (14, 3)
            idx = np.full(14, -1)
            n_people += 1
            for j in range(14):
                if valid[:, j].sum() < 2 or not np.all(np.isfinite(X[j])):
                    continue
                idx[j] = len(pts)
                for k, v in enumerate(order):
                    if valid[k, j]:
                        oc.append(v)
                        op.append(len(pts))
                        ouv.append(uv[k, j])
                pts.append(X[j])
            persons.append(idx)
    if not pts:
        raise PeopleError(
            "no person was seen by two cameras at once with the input rig (check "
            "that the detections' camera names and the rig's match, and that the "
            "rig is roughly right)"
        )
    return (np.asarray(pts), _Obs(np.asarray(oc), np.asarray(op), np.asarray(ouv)), n_people, persons)


ANCHOR_PX_PER_M = 1000.0
"""Weight of the scale anchor (see _Problem): 1 cm off costs as much as 10 px."""


@dataclass
class _Problem:
    """Camera pose changes (all but `fixed`) and points; plus one residual pair holding the
    distance of camera `anchor` from the fixed one: people fix no scale, and without it the
    solve can shrink the rig towards a point (seen with bad early associations)."""

    cams: list[Camera]
    obs: _Obs
    fixed: int
    n_points: int
    anchor: int = -1

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Pixels minus observations; the camera poses of x are changes to the starting ones:
        x_cam = dR (R0 X + t0) + dt."""
        C = len(self.cams)
        pose = np.insert(x[: 6 * (C - 1)].reshape(C - 1, 6), self.fixed, 0.0, axis=0)
        X = x[6 * (C - 1) :].reshape(-1, 3)
        dR = rodrigues(pose[:, :3])
        out = np.empty((len(self.obs.cam), 2))
        for i, (cam, rows) in enumerate(zip(self.cams, self._rows)):
            R = dR[i] @ cam.R
            t = dR[i] @ cam.t + pose[i, 3:]
            Xc = X[self.obs.point[rows]] @ R.T + t
            z = np.where(np.abs(Xc[:, 2]) < 1e-6, 1e-6, Xc[:, 2])
            out[rows] = distort_and_apply_k(Xc[:, :2] / z[:, None], cam.K, cam.dist)
        res = (out - self.obs.uv).ravel()
        if self.anchor < 0:
            return res
        i = self.anchor
        c = -(dR[i] @ self.cams[i].R).T @ (dR[i] @ self.cams[i].t + pose[i, 3:])
        d = np.linalg.norm(c - self.cams[self.fixed].center) - self._d0
        return np.r_[res, ANCHOR_PX_PER_M * d, 0.0]

    def __post_init__(self) -> None:
        self._rows = [np.flatnonzero(self.obs.cam == i) for i in range(len(self.cams))]
        if self.anchor >= 0:
            self._d0 = float(np.linalg.norm(self.cams[self.anchor].center - self.cams[self.fixed].center))

    def pattern(self) -> Pattern:
        C, M = len(self.cams), len(self.obs.cam)
        free = np.flatnonzero(self.obs.cam != self.fixed)
        ci = self.obs.cam - (self.obs.cam > self.fixed)
        rows, cols = [], []
        for k in range(2):
            for j in range(6):
                rows.append(2 * free + k)
                cols.append(6 * ci[free] + j)
            for j in range(3):
                rows.append(2 * np.arange(M) + k)
                cols.append(6 * (C - 1) + 3 * self.obs.point + j)
        if self.anchor >= 0:
            ca = self.anchor - (self.anchor > self.fixed)
            rows.append(np.full(6, 2 * M))
            cols.append(6 * ca + np.arange(6))
        groups = np.r_[np.tile(np.arange(6), C - 1), 6 + np.tile(np.arange(3), self.n_points)]
        return Pattern(
            np.concatenate(rows),
            np.concatenate(cols),
            groups.astype(int),
            (2 * M + (2 if self.anchor >= 0 else 0), 6 * (C - 1) + 3 * self.n_points),
        )

    def cameras(self, x: np.ndarray) -> list[Camera]:
        C = len(self.cams)
        pose = np.insert(x[: 6 * (C - 1)].reshape(C - 1, 6), self.fixed, 0.0, axis=0)
        R = rodrigues(pose[:, :3])
        return [
            Camera(c.name, c.K, c.dist, R[i] @ c.R, R[i] @ c.t + pose[i, 3:], c.width, c.height)
            for i, c in enumerate(self.cams)
        ]


def _solve(
    cams: list[Camera], points: np.ndarray, obs: _Obs, fixed: int, max_iter: int = 30
) -> tuple[list[Camera], np.ndarray, np.ndarray]:
    """Bundle adjustment with one outlier pass: cameras, points, dropped observations."""
    dropped = np.zeros(len(obs.cam), bool)
    x = np.r_[np.zeros(6 * (len(cams) - 1)), points.ravel()]
    far = [float(np.linalg.norm(c.center - cams[fixed].center)) for c in cams]
    anchor = int(np.argmax(far))
    for _ in range(2):
        keep = ~dropped
        prob = _Problem(cams, _Obs(obs.cam[keep], obs.point[keep], obs.uv[keep]), fixed, len(points), anchor)
        x = robust_lm(
            prob.residuals,
            x,
            prob.pattern(),
            HUBER_PX,
            max_iter=max_iter,
            tol=1e-9,
            schur=(6 * (len(cams) - 1), 3),
        ).x
        full = _Problem(cams, obs, fixed, len(points))
        err = np.linalg.norm(full.residuals(x).reshape(-1, 2), axis=1)
        spread = 1.4826 * float(np.median(err[keep]))
        bad = err > max(OUTLIER_PX, 4.0 * spread)
        if not np.any(bad & keep):
            break
        dropped |= bad
    return prob.cameras(x), x[6 * (len(cams) - 1) :].reshape(-1, 3), dropped


def _errors(cams: list[Camera], points: np.ndarray, obs: _Obs) -> np.ndarray:
    prob = _Problem(cams, obs, 0, len(points))
    return np.linalg.norm(
        prob.residuals(np.r_[np.zeros(6 * (len(cams) - 1)), points.ravel()]).reshape(-1, 2), axis=1
    )


def _scaled(cams: list[Camera], fixed: int, s: float) -> list[Camera]:
    """The rig scaled by s about the held camera's centre (its pose unchanged)."""
    c0 = cams[fixed].center
    return [
        Camera(c.name, c.K, c.dist, c.R, -c.R @ (c0 + s * (c.center - c0)), c.width, c.height) for c in cams
    ]


def _median_height(points: np.ndarray, persons: list[np.ndarray]) -> float:
    h = []
    for idx in persons:
        if idx[NOSE] < 0:
            continue
        d = [np.linalg.norm(points[idx[NOSE]] - points[idx[a]]) for a in ANKLES if idx[a] >= 0]
        if d:
            h.append(max(d) / NOSE_ANKLE_FRACTION)
    return float(np.median(h)) if h else math.nan


def refine_from_people(
    calib: Calibration,
    frames: list[dict[str, list[np.ndarray]]],
    fix: str | None = None,
    height: float | None = None,
    progress: bool = False,
) -> PeopleResult:
    """The rig refined from 2D people; frames: per instant, camera -> CMU14 (14, 3) x, y,
    score arrays (NaN = missing), as lift reads them."""
    from tqdm import tqdm

    names = list(calib.cameras)
    fix = names[0] if fix is None else fix
    if fix not in names:
        raise PeopleError(f"--fix {fix}: not a camera of the rig ({', '.join(names)})")
    fixed = names.index(fix)
    if height is not None and not 0.5 < height < 2.5:
        raise PeopleError(f"--height: expected a standing height in metres (0.5 .. 2.5), got {height}")
    idx_frames = [
        {
            names.index(c): [d for d in dets if np.isfinite(d[:, :2]).all(1).sum() >= MIN_COMMON_JOINTS]
            for c, dets in f.items()
        }
        for f in frames
    ]
    idx_frames = [{v: [d[:, :2] for d in dets] for v, dets in f.items()} for f in idx_frames]
    input_cams = [calib.cameras[n] for n in names]
    cams = list(input_cams)
    first_errors: tuple[np.ndarray, _Obs] | None = None
    focal = float(np.median([c.K[0, 0] for c in input_cams]))
    for k, frac in enumerate(tqdm(ASSOC, desc="refine", unit="round", disable=not progress)):
        threshold = frac * focal
        points, obs, n_people, persons = _build(cams, idx_frames, threshold)
        if first_errors is None:
            first_errors = (_errors(input_cams, points, obs), obs)
        # the early rounds only need a rig good enough for the next association
        cams, points, dropped = _solve(cams, points, obs, fixed, 30 if k == len(ASSOC) - 1 else 8)
    assert first_errors is not None
    seen = np.bincount(obs.cam[~dropped], minlength=len(names))
    lonely = [names[i] for i in range(len(names)) if seen[i] == 0]
    if lonely:
        raise PeopleError(
            f"camera(s) {', '.join(lonely)} saw no person that another camera "
            "saw at the same time: their poses cannot be refined (remove them or "
            "check their extrinsics)"
        )
    # scale: the input rig's spread about the held camera, or the people's height
    h_raw = _median_height(points, persons)
    if height is not None:
        if not math.isfinite(h_raw):
            raise PeopleError("--height: no person with a nose and an ankle in two views")
        s = height / h_raw
    else:

        def spread(cs: list[Camera]) -> float:
            return float(sum(np.linalg.norm(c.center - cs[fixed].center) for c in cs))

        s = spread(input_cams) / spread(cams)
    cams = _scaled(cams, fixed, s)
    points_s = cams[fixed].center + s * (points - cams[fixed].center)
    after = _errors(cams, points_s, obs)
    before_err, before_obs = first_errors
    reports = []
    for i, n in enumerate(names):
        mb = before_obs.cam == i
        eb = before_err[mb]
        eb = eb[eb <= np.percentile(eb, 95)] if len(eb) else eb  # the same share of outliers
        ma = (obs.cam == i) & ~dropped
        c0, c1 = input_cams[i], cams[i]
        rot = math.degrees(np.linalg.norm(rotvec(c1.R @ c0.R.T)))
        reports.append(
            PeopleReport(
                n,
                int(ma.sum()),
                _rms(eb),
                _rms(after[ma]),
                rot,
                float(np.linalg.norm(c1.center - c0.center)),
                int(((obs.cam == i) & dropped).sum()),
            )
        )
    out = Calibration(
        {c.name: c for c in cams},
        calib.space,
        dict(calib.image_topics),
        dict(calib.camera_info_topics),
        "calibrate people",
    )
    warnings = []
    if n_people < MIN_PEOPLE:
        warnings.append(
            f"only {n_people} person-instants seen by two or more cameras: the "
            f"refinement rests on few joints (a few hundred instants, people "
            "walking all over the space, make it trustworthy)"
        )
    for r in reports:
        if r.observations < MIN_OBSERVATIONS:
            warnings.append(
                f"camera {r.name}: only {r.observations} joint observations; its pose is weakly determined"
            )
    return PeopleResult(out, reports, n_people, len(points), s, h_raw * s, warnings)


def _rms(e: np.ndarray) -> float:
    return math.sqrt(float(np.mean(e**2))) if len(e) else math.nan


def format_report(result: PeopleResult, fix: str) -> str:
    lines = [
        f"{'camera':<14} {'obs':>6} {'RMS before':>10} {'RMS after':>9} {'rot. change':>11} "
        f"{'moved':>8} {'outliers':>8}"
    ]
    for r in result.reports:
        held = "  (held)" if r.name == fix else ""
        lines.append(
            f"{r.name:<14} {r.observations:>6} {r.rms_before:>10.2f} {r.rms_after:>9.2f} "
            f"{r.rotation_deg:>9.2f} d {100 * r.moved_m:>6.1f}cm {r.outliers:>8}{held}"
        )
    lines.append(
        f"{result.people} person-instants, {result.points} joints; scale x"
        f"{result.scale:.4f}; people's median height {result.height:.2f} m"
    )
    return "\n".join(lines)


def read_detections(path: Path, calib: Calibration, min_score: float) -> list[dict[str, list[np.ndarray]]]:
    """lift's input JSONL -> per line, camera -> CMU14 keypoints; bad lines are reported
    and skipped, as lift does."""
    from ..tools.lift import LineError, parse_line

    if not path.is_file():
        raise PeopleError(f"{path}: detections file not found")
    frames = []
    bad = 0
    with path.open("rb") as f:
        for number, raw in enumerate(f, start=1):
            try:
                line = raw.decode("utf-8")
                if not line.strip():
                    continue
                _, views = parse_line(line, calib.cameras, min_score)
            except (LineError, UnicodeDecodeError) as exc:
                bad += 1
                if bad <= 5:
                    print(f"calibrate people: {path}:{number}: {exc}; line skipped", file=sys.stderr)
                continue
            frames.append(views)
    if not frames:
        raise PeopleError(f"{path}: no usable line of detections")
    if bad:
        print(f"calibrate people: {bad} malformed line(s) skipped", file=sys.stderr)
    return frames


def detections_from_bag(
    path: Path, calib: Calibration, progress: bool = True, device: str = "cpu"
) -> list[dict[str, list[np.ndarray]]]:
    """Our 2D stage (the pretrained network, OpenPose-style grouping with sub-pixel peaks) on
    every synchronized set of the bag -> per set, camera -> CMU14 (14, 3) image pixels."""
    from ..config import Views2DConfig
    from ..decode.greedy2d import group_skeletons_2d
    from ..views2d import Views2D, map_to_image_points
    from .sources import scan_bag

    source = scan_bag(path, calibration=calib)
    net = Views2D(Views2DConfig(), device)
    frames: dict[str, dict[str, list[np.ndarray]]] = {}

    def visit(cam: str, frame: str, bgr: np.ndarray) -> None:
        heat, paf, a = net([bgr])[0]
        people = []
        for p in group_skeletons_2d(heat, paf):
            kp = p.copy()
            kp[:, :2] = map_to_image_points(_subpixel(heat, p[:, :2]), a)
            people.append(kp)
        frames.setdefault(frame, {})[cam] = people

    keys = source.read(visit, progress, grey=False)
    return [frames.get(k, {}) for k in keys]


def _subpixel(heat: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Integer map peaks (14, 2; NaN = missing) moved to the vertex of a parabola through
    each peak and its neighbours, per axis (a stride-8 map pixel is 8+ image pixels)."""
    out = uv.copy()
    h, w = heat.shape[1:]
    for j in range(len(uv)):
        if not np.all(np.isfinite(uv[j])):
            continue
        u, v = int(uv[j, 0]), int(uv[j, 1])
        m = heat[j]
        if 0 < u < w - 1:
            den = m[v, u - 1] - 2 * m[v, u] + m[v, u + 1]
            out[j, 0] += 0.5 * (m[v, u - 1] - m[v, u + 1]) / den if den < 0 else 0.0
        if 0 < v < h - 1:
            den = m[v - 1, u] - 2 * m[v, u] + m[v + 1, u]
            out[j, 1] += 0.5 * (m[v - 1, u] - m[v + 1, u]) / den if den < 0 else 0.0
    return out


def run_people(args: argparse.Namespace) -> int:
    from ..calib.load import load_calibration
    from ..calib.ours import save_calibration
    from ..outfiles import refuse_same

    refuse_same(args.output, [p for p in (args.cameras, args.detections, args.bag) if p], "-o")
    calib = load_calibration(args.cameras)
    if args.bag:
        frames = detections_from_bag(Path(args.bag), calib, not args.no_progress)
    else:
        frames = read_detections(Path(args.detections), calib, args.min_score)
    fix = args.fix or next(iter(calib.cameras))
    result = refine_from_people(calib, frames, fix, args.height, progress=not args.no_progress)
    save_calibration(result.calibration, args.output)
    print(format_report(result, fix))
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {args.output}: {len(result.calibration.cameras)} cameras")
    return 0
