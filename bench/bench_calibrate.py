"""`calibrate board` and `calibrate people` against their goals, over several seeds.

    .venv/bin/python -m bench.bench_calibrate [--seeds 1,2,3] [--lift-frames 40] [--no-lift]

board:  the rendered 4-camera session of test_calibrate (33 instants, ChArUco 7x5, 960x720,
        lens distortion): focal / centre error (%), RMS after the bundle adjustment (px), poses
        relative to each other (deg, mm), absolute camera centres in the world frame (mm),
        seconds (detection + calibration).
people: walkers seen by 4 and 5 cameras (3 px noise, 10 % missed joints, 5 % false
        detections), every camera off by 3 deg / 15 cm: rotation (deg) and centre (cm) errors
        after a similarity alignment, before and after, seconds.
lift:   lift (--no-track) of the same detections on the true, the bumped and the refined rig
        (5 cameras; here the held camera is the trusted one, not bumped, so the refined rig's
        world is the true one up to its scale): PCP (%) and MPJPE (cm) against the true joints.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from light3dpose_ros.calib.rig import Calibration
from light3dpose_ros.calibrate.board import Board
from light3dpose_ros.calibrate.people import refine_from_people
from light3dpose_ros.calibrate.render import (
    PeopleScene,
    board_rig,
    board_scene,
    people_rig,
    perturbed,
    relative_errors,
    similarity_errors,
    walkers_scene,
)
from light3dpose_ros.calibrate.rig import Views, calibrate_rig

BOARD = Board("charuco", (7, 5), 0.1, 0.075, "DICT_5X5_100")


def bench_board(seed: int) -> str:
    rng = np.random.default_rng(seed)
    cams = board_rig(rng)
    sc = board_scene(rng, BOARD, cams, 33)
    t0 = time.perf_counter()
    det = BOARD.detector()
    found = {}
    for (name, f), img in sc.images.items():
        d = det(img)
        if d is not None:
            found[name, str(f)] = d
    views = Views(
        [c.name for c in cams],
        [str(f) for f in range(33)],
        {c.name: (c.width, c.height) for c in cams},
        found,
    )
    res = calibrate_rig(BOARD, views, world_frame="0")
    secs = time.perf_counter() - t0
    est = [res.calibration.cameras[c.name] for c in cams]
    f_err = max(float(np.max(np.abs(np.diag(e.K)[:2] / np.diag(c.K)[:2] - 1))) for e, c in zip(est, cams))
    c_err = max(float(np.max(np.abs(e.K[:2, 2] / c.K[:2, 2] - 1))) for e, c in zip(est, cams))
    rms = max(r.rms_after for r in res.reports)
    rot, pos = relative_errors(est, cams)
    world = max(float(np.linalg.norm(e.center - c.center)) for e, c in zip(est, cams))
    return (
        f"board  seed {seed}: focal {100 * f_err:.3f} %  centre {100 * c_err:.3f} %  "
        f"RMS {rms:.3f} px  relative {rot:.3f} deg {1000 * pos:.2f} mm  world "
        f"{1000 * world:.2f} mm  {len(sc.images)} images  {secs:.1f} s"
    )


def people_case(
    seed: int, n_cams: int, frames: int = 50, trusted_first: bool = False
) -> tuple[PeopleScene, Calibration, Calibration, float]:
    """trusted_first: the first camera (the held one) keeps its true pose; the world of the
    refined rig is then the true one, up to the scale."""
    rng = np.random.default_rng(seed)
    true = people_rig(rng, n_cams)
    scene = walkers_scene(rng, true, frames)
    bumped = Calibration({c.name: perturbed(rng, c, 3.0, 0.15) for c in true})
    if trusted_first:
        bumped.cameras[true[0].name] = true[0]
    t0 = time.perf_counter()
    res = refine_from_people(bumped, scene.detections)
    return scene, bumped, res.calibration, time.perf_counter() - t0


def bench_people(seed: int, n_cams: int) -> str:
    scene, bumped, refined, secs = people_case(seed, n_cams)
    true = scene.cameras
    c0, r0, _ = similarity_errors([bumped.cameras[c.name] for c in true], true)
    c1, r1, _ = similarity_errors([refined.cameras[c.name] for c in true], true)
    return (
        f"people seed {seed} {n_cams} cams: rotation {r0:.2f} -> {r1:.3f} deg  centre "
        f"{100 * c0:.1f} -> {100 * c1:.2f} cm  {secs:.1f} s"
    )


def bench_lift(seed: int, frames: int) -> str:
    import json

    from light3dpose_ros.calib.ours import save_calibration
    from light3dpose_ros.cli import main
    from light3dpose_ros.eval.metrics import evaluate

    scene, bumped, refined, _ = people_case(seed, 5, frames, trusted_first=True)
    true = Calibration({c.name: c for c in scene.cameras})
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        det = Path(tmp) / "det.jsonl"
        det.write_text("\n".join(scene.jsonl_lines()) + "\n")
        for label, calib in (("true", true), ("bumped", bumped), ("refined", refined)):
            rig, res = Path(tmp) / f"{label}.yaml", Path(tmp) / f"{label}.jsonl"
            save_calibration(calib, rig)
            t0 = time.perf_counter()
            assert (
                main(
                    [
                        "lift",
                        "--cameras",
                        str(rig),
                        "--detections",
                        str(det),
                        "--output",
                        str(res),
                        "--no-track",
                    ]
                )
                == 0
            )
            preds = []
            for line in res.read_text().splitlines():
                people = json.loads(line)["people"]
                preds.append(
                    np.array(
                        [[j[:3] if j is not None else [np.nan] * 3 for j in p["joints"]] for p in people]
                    ).reshape(-1, 14, 3)
                )
            m = evaluate(preds, list(scene.joints))
            out.append(
                f"{label} PCP {100 * m['pcp']:.1f} % MPJPE {100 * m['mpjpe']:.1f} cm "
                f"{m['n_pred']} people found of {m['n_gt']} "
                f"({time.perf_counter() - t0:.0f} s)"
            )
    return f"lift   seed {seed} 5 cams {frames} frames: " + ";  ".join(out)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="1,2,3,4,5")
    p.add_argument("--lift-frames", type=int, default=40)
    p.add_argument("--no-lift", action="store_true")
    p.add_argument("--device", default="cpu", help="unused (numpy and OpenCV)")
    args = p.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    for s in seeds:
        print(bench_board(s), flush=True)
    for s in seeds:
        for n in (4, 5):
            print(bench_people(s, n), flush=True)
    if not args.no_lift:
        print(bench_lift(seeds[0], args.lift_frames), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
