"""Thread budget of the pipelined node's two stages, in process (no ROS): results per second.

    .venv/bin/python -m bench.bench_pipeline [--views 4] [--seconds 15] [--budgets 2:2,2:1,1:1]

Runs the node's own core (`node_core.core.NodeCore`) on the demo frame (Panoptic 00004500 at
--size): a feeder offers a new synchronized set every 1/--rate s (the cameras), and the stages
take the newest. Serial = one stage (views then fuse, the process's torch threads); each
budget `A:B` = the pipelined node with A torch threads in the 2D stage and B in the volumetric
half (the backends follow each stage thread's torch count). Prints results/s, mean latency (set
offered -> result), each stage's mean time, and the process's CPU time per result and cores
kept busy (less sensitive to a loaded machine than results/s).
The machine is shared: compare rows of one run, and run it more than once.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import threading
import time
from pathlib import Path

from bench.images import read_image

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "panoptic_demo"
CAMERAS = ["00_12", "00_13", "00_03", "00_06", "00_23"]
FRAME = "00004500"


def int_pair(text: str, sep: str) -> tuple[int, int]:
    """'960x540' -> (960, 540), '2:1' -> (2, 1)."""
    a, b = text.split(sep)
    return int(a), int(b)


class _Log:
    def info(self, message: str) -> None:
        pass

    warning = error = info


def run(
    est, images: dict, budget: tuple[int, int] | None, seconds: float, rate: float, warmup: float = 4.0
) -> dict[str, float]:
    from light3dpose_ros.node_core.core import NodeCore
    from light3dpose_ros.node_core.stages import Job, Stage, torch_threads

    latencies: list[float] = []

    def views(job: Job) -> Job:
        t0 = time.perf_counter()
        job.data = est.views(images, job.stamp_ns)
        job.times["views"] = time.perf_counter() - t0
        return job

    def fuse(job: Job) -> Job:
        t0 = time.perf_counter()
        est.fuse(job.data, job.stamp_ns)
        job.times["fuse"] = time.perf_counter() - t0
        latencies.append(time.monotonic() - job.last_in)
        return job

    def both(job: Job) -> Job:
        return fuse(views(job))

    stages = (
        [Stage("estimate", both, torch_threads(len(os.sched_getaffinity(0))))]
        if budget is None
        else [Stage("views", views, torch_threads(budget[0])), Stage("fuse", fuse, torch_threads(budget[1]))]
    )
    names = list(images)
    core = NodeCore(names, stages, _Log(), slop=0.01)
    core.start()
    stop = threading.Event()

    def feed() -> None:
        k = 0
        while not stop.is_set():
            for n in names:
                core.add(n, k * 10_000_000, None)
            k += 1
            stop.wait(1.0 / rate)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    time.sleep(warmup)  # first calls per thread count compile / load
    core.diagnostics()
    latencies.clear()
    cpu0, wall0 = time.process_time(), time.monotonic()
    time.sleep(seconds)
    d = core.diagnostics()
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    stop.set()
    core.close()
    v = d.values
    n = int(float(v["fps"]) * wall + 0.5)
    return {
        "fps": float(v["fps"]),
        "cpu_ms": 1e3 * cpu / n if n else float("nan"),
        "busy": cpu / wall,
        "latency_ms": 1e3 * statistics.mean(latencies) if latencies else float("nan"),
        "views_ms": float(v.get("views_ms_mean", "nan")),
        "fuse_ms": float(v.get("fuse_ms_mean", "nan")),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--views", type=int, default=4)
    p.add_argument("--seconds", type=float, default=15.0)
    p.add_argument("--rate", type=float, default=15.0, help="sets offered per second")
    p.add_argument("--size", default="960x540")
    p.add_argument("--budgets", default="2:2,2:1,1:1", help="A:B torch threads per stage")
    p.add_argument("--model", default="", help="'' = shipped; 'identity'")
    p.add_argument("--backend", default="auto", help="estimator.backend")
    p.add_argument("--repeat", type=int, default=1, help="rounds of all rows (noisy machine)")
    p.add_argument("--speed", default="auto", help="estimator.speed (runtime/speed.py)")
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    from bench.machine import machine_line

    print(machine_line())
    from light3dpose_ros.calib.load import load_calibration
    from light3dpose_ros.config import EstimatorConfig
    from light3dpose_ros.estimator import Estimator

    calib = load_calibration(DATA / "camera_parameters.json")
    names = CAMERAS[: args.views]
    size = int_pair(args.size, "x")
    images = {n: read_image(DATA / n / f"{n}_{FRAME}.jpg", size) for n in names}

    def estimator(threads: int) -> Estimator:
        """estimator.threads = the backend's threads per network (0: torch's count)."""
        cfg = EstimatorConfig(
            model=args.model, backend=args.backend, threads=threads, speed=args.speed, device=args.device
        )
        cfg.tracker.enabled = False
        est = Estimator(cfg, {n: calib.cameras[n] for n in names})
        est.estimate(images, 0)  # compile / load caches before timing
        return est

    rows: list[tuple[str, tuple[int, int] | None]] = [("serial", None)]
    rows += [(b, int_pair(b, ":")) for b in args.budgets.split(",") if b]
    print(
        f"{args.views} views {args.size}, {len(os.sched_getaffinity(0))} cores, "
        f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', '(unset)')}; "
        f"{estimator(0).describe()}"
    )
    print(
        f"{'stages':>8} {'results/s':>10} {'latency ms':>11} {'views ms':>9} {'fuse ms':>8} "
        f"{'CPU ms/result':>13} {'cores busy':>10}"
    )
    for _ in range(args.repeat):
        for label, budget in rows:
            est = estimator(0)  # the backends follow each stage thread's torch count
            r = run(est, images, budget, args.seconds, args.rate)
            print(
                f"{label:>8} {r['fps']:10.2f} {r['latency_ms']:11.0f} {r['views_ms']:9.0f} "
                f"{r['fuse_ms']:8.0f} {r['cpu_ms']:13.0f} {r['busy']:10.2f}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
