"""`light3dpose lift` beside a plain geometric triangulation of the same detections, in one run.

    .venv/bin/python -m bench.bench_lift [--frames 301] [--people 3] [--speed auto,fast]
                                         [--noise 3] [--json OUT]

The recording: --people synthetic walkers (synth/walkers.py) crossing the Panoptic stage for
--frames frames at 30 fps, seen by the 5 demo cameras of ../shared/data/panoptic_demo, every
joint projected with the real distortion plus --noise px of Gaussian noise, joints outside
the image missing; written as lift's JSONL input (cmu14 layout, people shuffled per view: no
identities across views). Then, timed per frame over the whole recording:
- lift: the command's own code (`tools/lift.py`: parse, render the maps, Estimator.fuse with
  the tracker) with each --speed profile;
- triangulation: the plain geometric pipeline on the same lines: parse (lift's own parser),
  match people across views (each person of the view with the most people starts a group; a
  person of another view joins the group whose two-view DLT reprojects its joints best, under
  --match-px), then per group every joint triangulated (geometry.triangulate, the undistorted
  DLT) from the views that see it;
- DLT only: the last step alone with the generator's identities (an oracle association: the
  least any triangulation pipeline costs).
Prints ms per frame, the lift / triangulation ratios, and the MPJPE of all against the truth.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.machine import estimator_info, machine_info, machine_line

ROOT = Path(__file__).resolve().parents[1]

DATA = ROOT.parent / "shared" / "data" / "panoptic_demo"
CAMERAS = ["00_03", "00_06", "00_12", "00_13", "00_23"]


def recording(
    frames: int, people: int, noise: float, cams: list[Any]
) -> tuple[list[dict[str, Any]], np.ndarray, np.ndarray, np.ndarray]:
    """(lift input lines, truth (F, P, 14, 3), pixels (F, V, P, 14, 2), seen (F, V, P, 14))."""
    from light3dpose_ros.synth.walkers import Walker

    rng = np.random.default_rng(0)
    walkers = []
    for i in range(people):
        a = 2 * np.pi * i / people
        start = (1.6 * np.cos(a), 1.6 * np.sin(a))
        walkers.append(
            Walker(
                [start, (-start[0], -start[1]), start],
                speed=0.6 + 0.2 * i,
                height=1.65 + 0.1 * i,
                phase0=float(i),
            )
        )
    truth = np.stack([[w.joints(f / 30.0) for w in walkers] for f in range(frames)])
    V = len(cams)
    px = np.zeros((frames, V, people, 14, 2))
    seen = np.zeros((frames, V, people, 14), bool)
    lines = []
    for f in range(frames):
        views: dict[str, list[dict[str, Any]]] = {}
        for v, cam in enumerate(cams):
            uv, front = cam.project(truth[f].reshape(-1, 3))
            uv = uv + rng.normal(0, noise, uv.shape)
            ok = front & cam.in_image(np.nan_to_num(uv, nan=-1e9))
            px[f, v] = uv.reshape(people, 14, 2)
            seen[f, v] = ok.reshape(people, 14)
            order = rng.permutation(people)
            views[cam.name] = [
                {
                    "layout": "cmu14",
                    "keypoints": [
                        [float(x), float(y), 0.9] if s else [0.0, 0.0, 0.0]
                        for (x, y), s in zip(px[f, v, p], seen[f, v, p])
                    ],
                }
                for p in order
            ]
        lines.append({"stamp_ns": int(f * 1e9 / 30), "views": views})
    return lines, truth, px, seen


def time_dlt(cams: list[Any], px: np.ndarray, seen: np.ndarray) -> tuple[float, np.ndarray]:
    from light3dpose_ros.geometry import triangulate

    F, _V, P = px.shape[:3]
    out = np.full((F, P, 14, 3), np.nan)
    t0 = time.perf_counter()
    for f in range(F):
        for p in range(P):
            out[f, p] = triangulate(cams, px[f, :, p], seen[f, :, p])
    return 1e3 * (time.perf_counter() - t0) / F, out


def triangulation_pipeline(
    texts: list[str], cams: dict[str, Any], match_px: float
) -> tuple[float, list[np.ndarray]]:
    """ms per frame of parse + cross-view matching + DLT (see the module doc), and the people
    (P, 14, 3) of every frame."""
    from light3dpose_ros.geometry import triangulate
    from light3dpose_ros.tools.lift import parse_line

    out = []
    t0 = time.perf_counter()
    for text in texts:
        _, views = parse_line(text, cams, 0.0)
        names = sorted(views, key=lambda n: -len(views[n]))
        groups = [[(names[0], kp)] for kp in views[names[0]]]
        for name in names[1:]:
            for kp in views[name]:
                best, best_err = None, match_px
                for g in groups:
                    ref_name, ref = g[0]
                    pair = [cams[ref_name], cams[name]]
                    uv = np.stack([ref[:, :2], kp[:, :2]])
                    ok = np.stack([ref[:, 2] > 0, kp[:, 2] > 0])
                    X = triangulate(pair, uv, ok)
                    good = np.isfinite(X).all(1)
                    if good.sum() < 4:
                        continue
                    err = np.mean(
                        [
                            np.linalg.norm(c.project(X[good])[0] - u[good], axis=1).mean()
                            for c, u in zip(pair, uv)
                        ]
                    )
                    if err < best_err:
                        best, best_err = g, err
                if best is not None and all(n != name for n, _ in best):
                    best.append((name, kp))
        people = []
        for g in groups:
            if len(g) < 2:
                continue
            uv = np.stack([kp[:, :2] for _, kp in g])
            ok = np.stack([kp[:, 2] > 0 for _, kp in g])
            people.append(triangulate([cams[n] for n, _ in g], uv, ok))
        out.append(np.asarray(people).reshape(-1, 14, 3))
    return 1e3 * (time.perf_counter() - t0) / len(texts), out


def time_lift(
    calib_path: Path, lines_path: Path, speed: str, calib: Any
) -> tuple[float, dict[str, Any], list[list[Any]]]:
    """ms per frame of lift's loop (the Estimator built before the clock starts)."""
    from light3dpose_ros.config import Config
    from light3dpose_ros.estimator import Estimator
    from light3dpose_ros.tools.lift import parse_line, render_detections
    from light3dpose_ros.types import ViewMaps

    cfg = Config().estimator
    cfg.speed = speed
    est = Estimator.for_maps(cfg, space=calib.space)
    cams = calib.cameras
    texts = lines_path.read_text().splitlines()
    results = []

    def one(text: str) -> list[Any]:
        stamp, views = parse_line(text, cams, 0.0)
        maps = {}
        for name, people in views.items():
            heat, paf, A = render_detections(cams[name], people)
            maps[name] = ViewMaps(cams[name], heat, paf, A, stamp)
        return est.fuse(maps, stamp)

    one(texts[0])  # warm-up (first inference plans)
    est.reset()
    t0 = time.perf_counter()
    for text in texts:
        results.append(one(text))
    return 1e3 * (time.perf_counter() - t0) / len(texts), estimator_info(est), results


def mpjpe(truth: np.ndarray, pred: list[list[Any]]) -> float:
    """Mean joint error (m) of each true person's nearest predicted person, where both exist
    (a prediction: a Skeleton3D or a (14, 3) array with NaN for missing joints)."""
    errs = []
    for gt, people in zip(truth, pred):
        for g in gt:
            best = None
            for s in people:
                j = np.where(s.valid[:, None], s.joints, np.nan) if hasattr(s, "valid") else s
                if not np.isfinite(j).any():
                    continue
                d = np.nanmean(np.linalg.norm(j - g, axis=1))
                best = d if best is None or d < best else best
            if best is not None and np.isfinite(best):
                errs.append(best)
    return float(np.mean(errs)) if errs else float("nan")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=301)
    p.add_argument("--people", type=int, default=3)
    p.add_argument("--noise", type=float, default=3.0)
    p.add_argument("--speed", default="auto,fast")
    p.add_argument(
        "--match-px",
        type=float,
        default=25.0,
        help="largest mean reprojection error (px) of a cross-view match",
    )
    p.add_argument("--json", default="")
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    from light3dpose_ros.calib.load import load_calibration
    from light3dpose_ros.calib.ours import save_calibration

    calib = load_calibration(DATA / "camera_parameters.json").subset(CAMERAS)
    cams = [calib.cameras[n] for n in CAMERAS]
    print(machine_line())
    lines, truth, px, seen = recording(args.frames, args.people, args.noise, cams)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        calib_path, lines_path = Path(tmp) / "rig.yaml", Path(tmp) / "in.jsonl"
        save_calibration(calib, calib_path)
        lines_path.write_text("\n".join(json.dumps(line) for line in lines) + "\n")
        dlt_ms, dlt = time_dlt(cams, px, seen)
        dlt_err = float(np.nanmean(np.linalg.norm(dlt - truth, axis=-1)))
        texts = lines_path.read_text().splitlines()
        tri_ms, tri = triangulation_pipeline(texts, calib.cameras, args.match_px)
        tri_err = mpjpe(truth, [list(t) for t in tri])
        print(f"{args.frames} frames, {args.people} people, {len(cams)} views, noise {args.noise:g} px")
        print(
            f"triangulation pipeline (parse, match, DLT): {tri_ms:7.2f} ms/frame, MPJPE "
            f"{100 * tri_err:.1f} cm, median people "
            f"{statistics.median(len(t) for t in tri):g}"
        )
        print(
            f"DLT only (oracle identities):               {dlt_ms:7.2f} ms/frame, MPJPE "
            f"{100 * dlt_err:.1f} cm"
        )
        for speed in args.speed.split(","):
            ms, path, pred = time_lift(calib_path, lines_path, speed, calib)
            err = mpjpe(truth, pred)
            found = statistics.median(len(r) for r in pred)
            print(
                f"lift speed {speed:>8} ({path['speed']}, V2V {path['v2v_precision']}): "
                f"{ms:7.1f} ms/frame = {ms / tri_ms:5.1f}x the triangulation pipeline, "
                f"{ms / dlt_ms:5.1f}x DLT only; MPJPE {100 * err:.1f} cm; median people "
                f"{found:g}",
                flush=True,
            )
            rows.append(
                {
                    "speed": speed,
                    **path,
                    "lift_ms": ms,
                    "triangulation_ms": tri_ms,
                    "dlt_ms": dlt_ms,
                    "ratio": ms / tri_ms,
                    "ratio_dlt": ms / dlt_ms,
                    "mpjpe_m": err,
                    "triangulation_mpjpe_m": tri_err,
                    "dlt_mpjpe_m": dlt_err,
                }
            )
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine_info(), "rows": rows}, indent=1))
        print(f"json: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
