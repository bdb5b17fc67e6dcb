"""Speed paths side by side on the real demo images: people found, 3D joints against a reference
path, and the in-process time of each, in one run.

    .venv/bin/python -m bench.bench_paths [--ref speed=full] [--paths speed=balanced speed=fast
        input=432x240 input=368x208,v2v=int8 ...] [--size 960x540] [--reps 3] [--json OUT]

A path is comma-separated settings: `speed=NAME` (estimator.speed), `input=WxH` (the 2D input),
`precision=P`, `backend=B`. Every path runs the 5 frames x 5 views of
../shared/data/panoptic_demo (images resized to --size, tracker off). Joints are compared with
the reference path's: each person matched to the reference person nearest in mean joint
distance (scipy's linear_sum_assignment), distances over the joints both have. Times: median of
--reps estimates of the first frame after a warm-up, in a worker thread (as the node runs them),
split into the 2D half and the volumetric half. The CPU is printed first: name it with every
number (docs/performance.md).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.images import read_image
from bench.machine import estimator_info, machine_info, machine_line

ROOT = Path(__file__).resolve().parents[1]

DATA = ROOT.parent / "shared" / "data" / "panoptic_demo"
CAMERAS = ["00_03", "00_06", "00_12", "00_13", "00_23"]
FRAMES = ["00004500", "00005514", "00006859", "00009348", "00013007"]


def parse_path(spec: str) -> dict[str, str]:
    out = {}
    for item in spec.split(","):
        key, sep, value = item.partition("=")
        if not sep or key not in ("speed", "input", "precision", "backend", "stages"):
            raise SystemExit(
                f"path {spec!r}: expected speed=, input=, precision=, backend= settings separated by commas"
            )
        out[key] = value
    return out


def estimator(spec: dict[str, str], calib: Any, device: str) -> Any:
    from light3dpose_ros.config import EstimatorConfig
    from light3dpose_ros.estimator import Estimator

    cfg = EstimatorConfig(device=device)
    cfg.tracker.enabled = False
    cfg.speed = spec.get("speed", "auto")
    cfg.precision = spec.get("precision", cfg.precision)
    cfg.backend = spec.get("backend", cfg.backend)
    cfg.views2d.stages = int(spec.get("stages", 0))
    if "input" in spec:
        cfg.views2d.input_width, cfg.views2d.input_height = map(int, spec["input"].split("x"))
    return Estimator(cfg, {n: calib.cameras[n] for n in CAMERAS})


def in_worker(fn: Any) -> Any:
    box: dict[str, Any] = {}
    t = threading.Thread(target=lambda: box.update(out=fn()))
    t.start()
    t.join()
    return box["out"]


def run_path(est: Any, frames: list[dict[str, np.ndarray]], reps: int) -> dict[str, Any]:
    results = [in_worker(lambda f=f: est.estimate(f, 0)) for f in frames]
    views, fuse, total = [], [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        in_worker(lambda: est.estimate(frames[0], 0))
        total.append(1e3 * (time.perf_counter() - t0))
        views.append(est.timing["views_ms"])
        fuse.append(est.timing["fuse_ms"])
    return {
        "people": [len(r) for r in results],
        "skeletons": results,
        "estimate_ms": statistics.median(total),
        "views_ms": statistics.median(views),
        "fuse_ms": statistics.median(fuse),
    }


def joint_distances(ref: list[list[Any]], got: list[list[Any]]) -> np.ndarray:
    """Distances (m) of matched people's joints, all frames together."""
    from scipy.optimize import linear_sum_assignment

    out: list[float] = []
    for a, b in zip(ref, got):
        if not a or not b:
            continue
        cost = np.full((len(a), len(b)), 1e3)
        for i, sa in enumerate(a):
            for j, sb in enumerate(b):
                both = sa.valid & sb.valid
                if both.any():
                    cost[i, j] = np.linalg.norm(sa.joints[both] - sb.joints[both], axis=1).mean()
        for i, j in zip(*linear_sum_assignment(cost)):
            both = a[i].valid & b[j].valid
            out += np.linalg.norm(a[i].joints[both] - b[j].joints[both], axis=1).tolist()
    return np.asarray(out)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ref", default="speed=full")
    p.add_argument(
        "--paths", nargs="+", default=["speed=balanced", "speed=fast", "input=432x240", "input=368x208"]
    )
    p.add_argument("--size", default="960x540")
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--json", default="")
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    from light3dpose_ros.calib.load import load_calibration

    calib = load_calibration(DATA / "camera_parameters.json")
    w, h = map(int, args.size.split("x"))
    frames = [{c: read_image(DATA / c / f"{c}_{f}.jpg", (w, h)) for c in CAMERAS} for f in FRAMES]
    print(machine_line())
    rows = []
    ref_out: dict[str, Any] | None = None
    print(
        f"{'path':>28} | {'2D input':>8} {'V2V':>5} | people          | joints vs ref cm: "
        f"median   p90   max | estimate ms  2D ms  3D ms"
    )
    for spec in [args.ref, *args.paths]:
        est = estimator(parse_path(spec), calib, args.device)
        out = run_path(est, frames, args.reps)
        if ref_out is None:
            ref_out = out
        d = joint_distances(ref_out["skeletons"], out["skeletons"]) * 100
        med, p90, mx = (
            (float(np.median(d)), float(np.quantile(d, 0.9)), float(d.max()))
            if len(d)
            else (float("nan"),) * 3
        )
        size = f"{est.cfg.views2d.input_width}x{est.cfg.views2d.input_height}"
        row = {
            "path": spec,
            **estimator_info(est),
            "people": out["people"],
            "joint_cm_median": med,
            "joint_cm_p90": p90,
            "joint_cm_max": mx,
            "estimate_ms": out["estimate_ms"],
            "views_ms": out["views_ms"],
            "fuse_ms": out["fuse_ms"],
        }
        rows.append(row)
        print(
            f"{spec:>28} | {size:>8} {est.v2v_precision:>5} | {out['people']!s:16s} | "
            f"{med:22.1f} {p90:5.1f} {mx:5.1f} | {out['estimate_ms']:11.0f} "
            f"{out['views_ms']:6.0f} {out['fuse_ms']:6.0f}",
            flush=True,
        )
    if args.json:
        Path(args.json).write_text(
            json.dumps({"machine": machine_info(), "size": args.size, "rows": rows}, indent=1)
        )
        print(f"json: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
