"""End-to-end speed of the node on CPU (or --device cuda): backends side by side, same run.

    .venv/bin/python -m bench.bench_node [--backends auto,torch] [--views 1,4,5,10]
                                         [--seconds 20] [--json OUT.json]

Two measurements per number of views, on the demo frame (Panoptic 00004500, resized to --size):
- in process: `Estimator.estimate` wall time (median of --reps, after a warm-up), split into the
  2D half (`views_ms`) and the volumetric half (`fuse_ms`), and the throughput it allows;
- through ROS 2: the node in its own process, fake cameras publishing at --rate Hz in another, and
  this process listening: throughput (results per second) and end-to-end latency = time a
  result arrives here - time the last image of its set was published (median and p90). The node
  always takes the newest set, so when it is slower than the cameras, latency = processing time
  plus the wait for the set in progress to finish. The cameras default to 10 Hz: at 5 Hz a
  node that keeps up shows 5 results/s whatever its headroom (the camera rate is the ceiling).
The model is --model (default: the shipped one if present, else the untrained 'identity').
Every number of views runs each backend of --backends in turn (estimator.backend; `resolved` =
what `auto` chose), so a busy machine slows all of them alike: compare ratios within one run.
--json writes one row per (backend, views): backend, resolved, views, ros_fps, inproc_fps,
latency_p50_ms, latency_p90_ms, views_ms, fuse_ms (and pipelined, precision, people,
inproc_cpu_ms = this process's CPU time per estimate, all threads). "node 2D / 3D" are the
node's own stage times from /diagnostics. Views 6-10 reuse the 5 demo images on 5 more cameras
of the rig (work of 10 views; the people found are not meaningful there).
In-process timing runs in a worker thread, as the node's inference does (on a loaded machine
torch's intra-op pool in the main thread is far slower: docs/performance.md, "Timing on a
loaded CPU").
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from bench.images import read_image
from bench.machine import estimator_info, machine_info, machine_line
from bench.rosgraph import cameras_command, node_command, ros_env, stop_graph

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "panoptic_demo"
CALIB = DATA / "camera_parameters.json"
CAMERAS = ["00_12", "00_13", "00_03", "00_06", "00_23"]  # 1 view = 00_12 (sees all 3 people)
# Views 6-10: other HD cameras of the rig showing the 5 real views' images again (the demo has
# images of 5 cameras only): the work per set is that of 10 views, the people found are not.
EXTRA_CAMERAS = ["00_01", "00_09", "00_16", "00_20", "00_27"]
FRAME = "00004500"
NO_ROS = {
    "fps": float("nan"),
    "lat_ms": float("nan"),
    "p90_ms": float("nan"),
    "node_views_ms": float("nan"),
    "node_fuse_ms": float("nan"),
    "n": 0,
}


def cpu_seconds() -> float:
    """CPU time of this process, all threads (steadier than wall time on a shared machine)."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def camera_names(views: int) -> list[str]:
    names = (CAMERAS + EXTRA_CAMERAS)[:views]
    if len(names) < views:
        raise SystemExit(f"--views {views}: at most {len(names)} views here")
    return names


def image_folder(tmp: Path) -> Path:
    """The demo's images, plus links for EXTRA_CAMERAS to the 5 real views' files."""
    for real, extra in zip(CAMERAS, EXTRA_CAMERAS):
        (tmp / extra).mkdir(parents=True, exist_ok=True)
        (tmp / extra / f"{extra}_{FRAME}.jpg").symlink_to(DATA / real / f"{real}_{FRAME}.jpg")
    for real in CAMERAS:
        (tmp / real).symlink_to(DATA / real)
    return tmp


def default_model() -> str:
    from light3dpose_ros.estimator import EstimatorError, shipped_model_path

    try:
        return str(shipped_model_path())
    except EstimatorError:
        return "identity"


def in_process(args: argparse.Namespace, views: int, backend: str) -> dict[str, Any]:
    from light3dpose_ros.calib.load import load_calibration
    from light3dpose_ros.config import EstimatorConfig
    from light3dpose_ros.estimator import Estimator

    calib = load_calibration(CALIB)
    names = camera_names(views)
    cfg = EstimatorConfig(
        device=args.device, precision=args.precision, model=args.model, backend=backend, speed=args.speed
    )
    cfg.views2d.input_width, cfg.views2d.input_height = args.input
    cfg.tracker.enabled = False
    est = Estimator(cfg, {n: calib.cameras[n] for n in names})
    images = {n: read_image(args.images / n / f"{n}_{FRAME}.jpg", args.size) for n in names}
    out: dict[str, Any] = {}

    def measure() -> None:  # in a worker thread, as the node runs it (see the module doc)
        est.estimate(images, 0)
        total, cpu, v_ms, f_ms, people = [], [], [], [], 0
        for _ in range(args.reps):
            c0, t0 = cpu_seconds(), time.perf_counter()
            people = len(est.estimate(images, 0))
            total.append(1e3 * (time.perf_counter() - t0))
            cpu.append(1e3 * (cpu_seconds() - c0))
            v_ms.append(est.timing["views_ms"])
            f_ms.append(est.timing["fuse_ms"])
        out.update(
            ms=statistics.median(total),
            cpu_ms=statistics.median(cpu),
            views_ms=statistics.median(v_ms),
            fuse_ms=statistics.median(f_ms),
            people=people,
            precision=est.precision,
            resolved=est.backend,
            path=estimator_info(est),
        )

    worker = threading.Thread(target=measure)
    worker.start()
    worker.join()
    return out


def through_ros(
    args: argparse.Namespace, views: int, domain: int, backend: str, pipelined: bool = True
) -> dict[str, float]:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray
    from rclpy.executors import SingleThreadedExecutor

    from light3dpose_ros.msgs.stamps import stamp_to_ns

    names = camera_names(views)
    env = dict(os.environ, **ros_env(domain))
    node = subprocess.Popen(
        node_command(
            CALIB,
            names,
            ["--model", args.model, "--device", args.device],
            {
                "precision": args.precision,
                "backend": backend,
                "tracking": "false",
                "input_width": str(args.input[0]),
                "input_height": str(args.input[1]),
                "speed": args.speed,
                "pipelined": str(pipelined).lower(),
            },
        ),
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=open(args.node_log, "a") if args.node_log else subprocess.DEVNULL,  # noqa: SIM115
    )
    cams = subprocess.Popen(
        cameras_command(CALIB, args.images, names, FRAME, f"{args.size[0]}x{args.size[1]}", args.rate),
        cwd=ROOT,
        env=env,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    sent: dict[int, int] = {}  # any stamp of a frame -> when its last image went out

    def read() -> None:
        assert cams.stdout is not None  # stdout=PIPE
        for line in cams.stdout:
            if line.startswith("{"):
                frame = json.loads(line)
                for stamp in frame["stamps"].values():
                    sent[stamp] = frame["sent_ns"]

    threading.Thread(target=read, daemon=True).start()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    listener = rclpy.create_node("bench_listener", context=ctx)
    results: list[tuple[int, int]] = []  # (arrival ns, set stamp)

    def poses(msg: PoseArray) -> None:
        results.append((time.time_ns(), stamp_to_ns(msg.header.stamp)))

    listener.create_subscription(PoseArray, "/light3dpose/poses", poses, 10)
    stage_ms: dict[str, list[float]] = {"views": [], "fuse": []}  # the node's own, per period

    def diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if not results or float(values.get("fps", 0)) <= 0:
                continue
            for key, times in stage_ms.items():
                if f"{key}_ms_mean" in values:
                    times.append(float(values[f"{key}_ms_mean"]))

    listener.create_subscription(DiagnosticArray, "/diagnostics", diagnostics, 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(listener)
    try:
        deadline = time.time() + args.startup
        while not results and time.time() < deadline and node.poll() is None:
            ex.spin_once(timeout_sec=0.1)
        if not results:
            return dict(NO_ROS)
        start = time.time_ns()
        end = time.time() + args.seconds
        while time.time() < end:
            ex.spin_once(timeout_sec=0.1)
        window = [(t, s) for t, s in results if t >= start]
        lat = sorted(1e-6 * (t - sent[s]) for t, s in window if s in sent)
        return {
            "fps": len(window) / args.seconds,
            "n": len(window),
            **{f"node_{k}_ms": statistics.median(v) if v else float("nan") for k, v in stage_ms.items()},
            "lat_ms": statistics.median(lat) if lat else float("nan"),
            "p90_ms": lat[int(0.9 * (len(lat) - 1))] if lat else float("nan"),
        }
    finally:
        stop_graph((cams, node), ex, listener, ctx)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--precision", default="auto")
    parser.add_argument(
        "--backends", default="auto,torch", help="estimator.backend values, measured side by side"
    )
    parser.add_argument("--json", default="", help="write the rows to this JSON file")
    parser.add_argument("--node-log", default="", help="append the node's stderr to this file")
    parser.add_argument("--model", default=None, help="checkpoint, 'identity' or '' (shipped)")
    parser.add_argument("--views", default="1,4,5")
    parser.add_argument("--size", default="960x540", help="image size published / estimated")
    parser.add_argument("--input", default="0x0", help="2D network input WxH (0x0 = from the speed profile)")
    parser.add_argument(
        "--speed", default="auto", help="estimator.speed: auto, full, balanced, fast (runtime/speed.py)"
    )
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument(
        "--rate",
        type=float,
        default=10.0,
        help="camera rate (Hz) for ROS runs; above the node's rate, so that the "
        "results per second measure the node, not the cameras",
    )
    parser.add_argument("--seconds", type=float, default=20.0, help="ROS measuring window")
    parser.add_argument("--startup", type=float, default=240.0, help="max wait for a 1st result")
    parser.add_argument("--no-ros", action="store_true", help="in-process numbers only")
    parser.add_argument(
        "--pipelined",
        default="on",
        help="the node's pipelined parameter: on, off, or on,off (one ROS row each, side by side in one run)",
    )
    args = parser.parse_args()
    tmp = tempfile.TemporaryDirectory(prefix="bench_node_")
    args.images = image_folder(Path(tmp.name))
    args.model = default_model() if args.model is None else args.model
    args.size = tuple(int(x) for x in args.size.lower().split("x"))
    args.input = tuple(int(x) for x in args.input.lower().split("x"))
    views = [int(v) for v in args.views.split(",")]
    names = [b.strip() for b in args.backends.split(",") if b.strip()]
    pipes = [p.strip() == "on" for p in args.pipelined.split(",") if p.strip()]
    machine = machine_info()
    print(machine_line(machine))
    print(
        f"model {args.model}; device {args.device}; images {args.size[0]}x{args.size[1]}; "
        f"speed {args.speed}; 2D input {'x'.join(map(str, args.input))} (0x0 = from the "
        f"speed profile); cameras publish at {args.rate:g} Hz; {os.cpu_count()} CPUs"
    )
    print(
        f"{'backend':>16} {'views':>5} | {'estimate ms':>11} {'CPU ms':>7} {'2D ms':>8} "
        f"{'3D ms':>8} "
        f"{'max fps':>7} {'people':>6} | {'ROS fps':>7} {'latency ms':>10} {'p90 ms':>8} "
        f"{'node 2D':>7} {'node 3D':>7} {'results':>7}"
    )
    domain = 1 + (os.getpid() * 11) % 100
    rows: list[dict[str, Any]] = []
    for v in views:
        for backend in names:
            a = in_process(args, v, backend)
            path = a["path"]
            print(
                f"{'':>16} {v:>5} | path: {path['backend']} {path['precision']}, V2V "
                f"{path['v2v_precision']}, speed {path['speed']} ({path['speed_why']}), 2D "
                f"input {path['input']}, {path['stages'] or 'all'} stages",
                flush=True,
            )
            for pipe in pipes:
                r = dict(NO_ROS) if args.no_ros else through_ros(args, v, domain, backend, pipe)
                label = backend if backend != "auto" else f"auto={a['resolved']}"
                label += "" if pipes == [True] else f" pipe {'on' if pipe else 'off'}"
                print(
                    f"{label:>16} {v:>5} | {a['ms']:>11.0f} {a['cpu_ms']:>7.0f} "
                    f"{a['views_ms']:>8.0f} "
                    f"{a['fuse_ms']:>8.0f} {1e3 / a['ms']:>7.2f} {a['people']:>6} | "
                    f"{r['fps']:>7.2f} {r['lat_ms']:>10.0f} {r['p90_ms']:>8.0f} "
                    f"{r['node_views_ms']:>7.0f} {r['node_fuse_ms']:>7.0f} {r['n']:>7}",
                    flush=True,
                )
                rows.append(
                    {
                        "backend": backend,
                        "resolved": a["resolved"],
                        "views": v,
                        "pipelined": pipe,
                        "ros_fps": r["fps"],
                        "inproc_fps": 1e3 / a["ms"],
                        "latency_p50_ms": r["lat_ms"],
                        "latency_p90_ms": r["p90_ms"],
                        "views_ms": a["views_ms"],
                        "fuse_ms": a["fuse_ms"],
                        "precision": a["precision"],
                        "people": a["people"],
                        "inproc_cpu_ms": a["cpu_ms"],
                        **path,
                        "machine": machine,
                    }
                )
            ons = [row for row in rows if row["views"] == v and row["backend"] == backend]
            if len(ons) == 2 and ons[0]["pipelined"] != ons[1]["pipelined"]:
                on, off = sorted(ons, key=lambda row: not row["pipelined"])
                print(
                    f"{'':>16} {v:>5} | pipelined / serial through ROS: "
                    f"{on['ros_fps'] / off['ros_fps']:.2f}x",
                    flush=True,
                )
        base = {row["backend"]: row for row in rows if row["views"] == v and row["pipelined"] == pipes[0]}
        if "auto" in base and "torch" in base and len(base) > 1:
            ratio = base["auto"]["ros_fps"] / base["torch"]["ros_fps"]
            inproc = base["auto"]["inproc_fps"] / base["torch"]["inproc_fps"]
            cpu = base["torch"]["inproc_cpu_ms"] / base["auto"]["inproc_cpu_ms"]
            print(
                f"{'':>16} {v:>5} | auto / torch: {inproc:.2f}x in process ({cpu:.2f}x by "
                f"CPU time), {ratio:.2f}x through ROS",
                flush=True,
            )
    if args.json:
        clean = [
            {k: None if isinstance(x, float) and math.isnan(x) else x for k, x in row.items()} for row in rows
        ]  # NaN (no result) -> null
        Path(args.json).write_text(json.dumps(clean, indent=1) + "\n")
        print(f"json: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
