"""Split (view nodes -> fusion node) vs single node: bytes per view per frame, accuracy, latency.

1. Bytes per view per frame on the demo frame (1920x1080, 5 views): raw bgr8 image, JPEG, and the
   maps in every codec setting (payload and the serialized ROS messages, CameraInfo included).
2. Accuracy of each codec setting: max abs error of the maps, and the final 3D skeletons
   (Estimator.fuse on decoded maps vs on the float maps, tracker off) over demo frames and rigs:
   how often the skeleton set changes, and the largest joint shift otherwise.
3. End-to-end latency on this machine, split vs single, in the same run: separate processes over
   DDS (localhost), the last image published -> PoseArray received (see `latency`).

Usage: .venv/bin/python -m bench.bench_split [--device cpu] [--model PATH|identity] [--frames N]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from bench.images import read_image
from bench.rosgraph import ros_env
from light3dpose_ros.calib.load import load_calibration
from light3dpose_ros.config import EstimatorConfig
from light3dpose_ros.mapcodec import MapCodec, decode, max_abs_error

REPO = Path(__file__).resolve().parents[1]

DEMO = REPO.parent / "shared" / "data" / "panoptic_demo"
CAMERAS = ("00_03", "00_06", "00_12", "00_13", "00_23")
FRAME = "00004500"
# (heat bits, PAF bits, payload); (12, 8, "png") is the default
SETTINGS = (
    (8, 8, "png"),
    (8, 8, "raw"),
    (10, 10, "png"),
    (8, 12, "png"),
    (12, 8, "png"),
    (12, 12, "png"),
    (16, 16, "png"),
    (16, 16, "raw"),
)
ACCURACY_CODECS = ((8, 8), (10, 10), (8, 12), (12, 8), (12, 12), (16, 16))


def demo_images() -> dict[str, np.ndarray]:
    return {c: read_image(DEMO / c / f"{c}_{FRAME}.jpg") for c in CAMERAS}


def default_model() -> str:
    from light3dpose_ros.estimator import IDENTITY_MODEL, EstimatorError, shipped_model_path

    try:
        return str(shipped_model_path())
    except EstimatorError:
        return IDENTITY_MODEL


def msg_bytes(msg: object) -> int:
    from rclpy.serialization import serialize_message

    return len(serialize_message(msg))


def bytes_per_frame(device: str, model: str) -> None:
    from light3dpose_ros.estimator import Estimator
    from light3dpose_ros.msgs.sensor import bgr_to_compressed, bgr_to_image
    from light3dpose_ros.ros.messages import rclpy_factory

    make = rclpy_factory()
    from light3dpose_ros.ros.mapmsg import view_maps_to_msgs

    images = demo_images()
    calib = load_calibration(DEMO / "camera_parameters.json").subset(CAMERAS)
    cfg = EstimatorConfig(device=device, model=model, precision="fp32")
    cfg.tracker.enabled = False
    est = Estimator(cfg, calib.cameras)
    maps = est.views(images, 1)
    h, w = next(iter(maps.values())).shape
    print(
        f"model: {est.model_source}; 2D input {cfg.views2d.input_width}x"
        f"{cfg.views2d.input_height} -> maps {w}x{h}"
    )

    print("\n## bytes per view per frame (mean over the 5 demo views, 1920x1080)")
    print(f"{'what':38s} {'payload B':>10s} {'messages B':>11s} {'vs raw':>7s}  encode ms  decode ms")
    raw = float(np.mean([im.nbytes for im in images.values()]))
    rows: list[tuple[str, float, float, float, float]] = []
    rows.append(
        (
            "raw image bgr8",
            raw,
            float(np.mean([msg_bytes(bgr_to_image(make, im, 1, "c")) for im in images.values()])),
            0.0,
            0.0,
        )
    )
    for q in (90, 75):
        t0 = time.perf_counter()
        jpgs = [bgr_to_compressed(make, im, 1, "c", "jpeg", q) for im in images.values()]
        enc = 1e3 * (time.perf_counter() - t0) / len(jpgs)
        t0 = time.perf_counter()
        for m in jpgs:
            cv2.imdecode(np.frombuffer(bytes(m.data), np.uint8), cv2.IMREAD_COLOR)
        dec = 1e3 * (time.perf_counter() - t0) / len(jpgs)
        rows.append(
            (
                f"JPEG q{q} image",
                float(np.mean([len(m.data) for m in jpgs])),
                float(np.mean([msg_bytes(m) for m in jpgs])),
                enc,
                dec,
            )
        )
    rows.append(
        (
            "maps float32 (40 x h x w)",
            float(np.mean([m.heatmaps.nbytes + m.pafs.nbytes for m in maps.values()])),
            float("nan"),
            0,
            0,
        )
    )
    errors = {}
    for hb, pb, comp in SETTINGS:
        codec = MapCodec(heat_bits=hb, paf_bits=pb, compression=comp)
        t0 = time.perf_counter()
        encoded = [codec.encode(m) for m in maps.values()]
        t_enc = 1e3 * (time.perf_counter() - t0) / len(encoded)
        t0 = time.perf_counter()
        decoded = {n: decode(d, comp, meta, maps[n].camera, 1) for n, (d, meta, _) in zip(maps, encoded)}
        t_dec = 1e3 * (time.perf_counter() - t0) / len(encoded)
        wire = float(
            np.mean(
                [sum(msg_bytes(x) for x in view_maps_to_msgs(m, codec, 1, "c")[:2]) for m in maps.values()]
            )
        )
        rows.append(
            (
                f"maps heat {hb} PAF {pb} bit {comp} (+ info)",
                float(np.mean([len(d) for d, _, _ in encoded])),
                wire,
                t_enc,
                t_dec,
            )
        )
        errors[(hb, pb, comp)] = (decoded, sum(c for _, _, c in encoded))
    for name, payload, wire, t_enc, t_dec in rows:
        print(f"{name:38s} {payload:10.0f} {wire:11.0f} {raw / payload:6.0f}x  {t_enc:9.2f}  {t_dec:9.2f}")

    print("\n## map error vs the float maps (5 views, frame 00004500)")
    print(f"{'heat/PAF bits':18s} {'clipped':>8s} {'heat max err':>13s} {'paf max err':>12s}")
    for (hb, pb, comp), (decoded, clipped) in errors.items():
        e_heat = max(max_abs_error(maps[n], decoded[n])[0] for n in maps)
        e_paf = max(max_abs_error(maps[n], decoded[n])[1] for n in maps)
        print(f"{hb:2d}/{pb:2d} bit {comp:9s} {clipped:8d} {e_heat:13.5f} {e_paf:12.5f}")


ACCURACY_CASES = (
    (2, (328, 184), (480, 270), 5),
    (5, (328, 184), (480, 270), 5),
    (5, (656, 368), (1920, 1080), 3),
)  # views, 2D input, image size, frames
FRAMES = ("00004500", "00005514", "00006859", "00009348", "00013007")


def joint_accuracy(device: str, model: str) -> None:
    """Estimator.fuse on decoded maps vs on the float maps, over demo frames and rigs."""
    from light3dpose_ros.estimator import IDENTITY_MODEL, Estimator

    calib = load_calibration(DEMO / "camera_parameters.json")
    order = ("00_12", "00_13", "00_03", "00_06", "00_23")
    bits_list = ACCURACY_CODECS
    changed = {b: 0 for b in bits_list}
    worst = {b: 0.0 for b in bits_list}
    cases = 0
    print(
        "\n## 3D result with decoded maps vs float maps (PNG; tracker off"
        + (
            "; identity model: peak_threshold 0.2, min_joints 6 with 5 views"
            if model == IDENTITY_MODEL
            else ""
        )
        + ")"
    )
    print(
        f"{'views':>5s} {'input':>8s} {'frame':>9s} {'people':>6s}  "
        + "  ".join(f"{f'heat {h} PAF {p}':>18s}" for h, p in bits_list)
    )
    for views, (iw, ih), size, nframes in ACCURACY_CASES:
        cfg = EstimatorConfig(device=device, model=model, precision="fp32")
        cfg.tracker.enabled = False
        cfg.views2d.input_width, cfg.views2d.input_height = iw, ih
        if model == IDENTITY_MODEL and views == 5:  # the untrained vote finds nobody at 0.3
            cfg.decode.peak_threshold, cfg.decode.min_joints = 0.2, 6
        est = Estimator(cfg, calib.subset(order[:views]).cameras)
        for frame in FRAMES[:nframes]:
            images = {c: read_image(DEMO / c / f"{c}_{frame}.jpg", size) for c in order[:views]}
            maps = est.views(images, 1)
            ref = est.fuse(maps, 1)
            cells = []
            for bits in bits_list:
                codec = MapCodec(heat_bits=bits[0], paf_bits=bits[1])
                dec = {}
                for n, m in maps.items():
                    data, meta, _ = codec.encode(m)
                    dec[n] = decode(data, "png", meta, m.camera, 1)
                result = joint_error_mm(ref, est.fuse(dec, 1))
                try:
                    mm = float(result)
                except ValueError:
                    mm = float("inf")
                if mm > 10.0:  # a different skeleton set or assembly, not a small shift
                    changed[bits] += 1
                else:
                    worst[bits] = max(worst[bits], mm)
                cells.append(f"{result:>18s}")
            cases += 1
            print(f"{views:5d} {iw:4d}x{ih:<3d} {frame:>9s} {len(ref):6d}  " + "  ".join(cells), flush=True)
    print(f"{'heat/PAF bits':>13s}  {'set changed':>12s}  {'max joint change otherwise (mm)':>32s}")
    for bits in bits_list:
        print(f"{bits[0]:8d}/{bits[1]:<4d}  {changed[bits]:5d} of {cases:<3d}  {worst[bits]:32.2f}")


def joint_error_mm(ref: list, other: list) -> str:
    """Max joint distance (mm) after matching people by mean joint distance; '-' if none."""
    if len(ref) != len(other):
        return f"count {len(ref)} vs {len(other)}"
    if not ref:
        return "-"
    from scipy.optimize import linear_sum_assignment

    cost = np.array([[np.nanmean(np.linalg.norm(a.joints - b.joints, axis=1)) for b in other] for a in ref])
    rows, cols = linear_sum_assignment(np.nan_to_num(cost, nan=1e9))
    worst = 0.0
    for r, c in zip(rows, cols):
        a, b = ref[r], other[c]
        if not np.array_equal(a.valid, b.valid):
            return "joint sets differ"
        d = np.linalg.norm(a.joints[a.valid] - b.joints[b.valid], axis=1)
        worst = max(worst, float(d.max()) if d.size else 0.0)
    return f"{1e3 * worst:.2f}"


# ------------------------------------------------------------------------------------------------
# 3. End-to-end latency, split vs single, one machine
# ------------------------------------------------------------------------------------------------
STARTUP_TIMEOUT = 300.0
FRAME_TIMEOUT = 120.0


class Rig:
    """This process publishes the cameras (JPEG + CameraInfo) and listens to /light3dpose/poses;
    the nodes run as subprocesses on a private ROS domain."""

    def __init__(self, cameras: list[str], quality: int = 90) -> None:
        import rclpy
        from geometry_msgs.msg import PoseArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, CompressedImage

        from light3dpose_ros.msgs.names import camera_topics
        from light3dpose_ros.msgs.sensor import bgr_to_compressed, camera_to_info
        from light3dpose_ros.msgs.stamps import stamp_to_ns
        from light3dpose_ros.ros.messages import rclpy_factory

        make = rclpy_factory()
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("bench_split", context=self.ctx)
        calib = load_calibration(DEMO / "camera_parameters.json")
        images = demo_images()
        self.out = []
        for name in cameras:
            image_topic, info_topic = camera_topics(name, compressed=True)
            self.out.append(
                (
                    bgr_to_compressed(make, images[name], 0, name, "jpeg", quality),
                    camera_to_info(make, calib.cameras[name], 0, name),
                    self.node.create_publisher(CompressedImage, image_topic, qos_profile_sensor_data),
                    self.node.create_publisher(CameraInfo, info_topic, qos_profile_sensor_data),
                )
            )
        self.received: dict[int, float] = {}  # set stamp -> when its first result arrived

        def poses(msg: PoseArray) -> None:
            self.received.setdefault(stamp_to_ns(msg.header.stamp), time.monotonic())

        self.node.create_subscription(
            PoseArray,
            "/light3dpose/poses",
            poses,
            QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE),
        )
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def spin_until(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)
            if cond():
                return True
        return False

    def frame(self, stamp: int) -> float | None:
        """Publish one frame of every camera; seconds until its PoseArray came (None: never)."""
        from builtin_interfaces.msg import Time

        from light3dpose_ros.msgs.stamps import ns_to_stamp

        t0 = time.monotonic()
        for image, info, image_pub, info_pub in self.out:
            image.header.stamp = info.header.stamp = ns_to_stamp(stamp, Time)
            info_pub.publish(info)
            image_pub.publish(image)
        if not self.spin_until(lambda: stamp in self.received, FRAME_TIMEOUT):
            return None
        return self.received[stamp] - t0

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def start_nodes(
    kind: str, cameras: list[str], params: Path, model: str, logdir: Path
) -> list[tuple[subprocess.Popen, Path, str]]:
    cli = [sys.executable, "-m", "light3dpose_ros.cli"]
    common = [
        "--calibration",
        str(DEMO / "camera_parameters.json"),
        "--model",
        model,
        "--params-file",
        str(params),
    ]
    specs = (
        [("node", ",".join(cameras), "light3dpose", "publishing /light3dpose/markers")]
        if kind == "single"
        else [("view_node", c, f"view_{c}", "publishing maps on") for c in cameras]
        + [("fusion_node", ",".join(cameras), "light3dpose", "publishing /light3dpose/markers")]
    )
    procs = []
    for command, cams, name, ready in specs:
        log = logdir / f"{kind}_{name}.log"
        procs.append(
            (
                subprocess.Popen(
                    [*cli, command, *common, "--cameras", cams, "--ros-args", "-r", f"__node:={name}"],
                    cwd=REPO,
                    stdout=log.open("w"),
                    stderr=subprocess.STDOUT,
                ),
                log,
                ready,
            )
        )
    return procs


def stop_nodes(procs: list) -> None:
    for proc, _, _ in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    for proc, _, _ in procs:
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()


def latency(
    device: str, model: str, cameras: list[str], input_size: tuple[int, int], frames: int, warmup: int
) -> None:
    import tempfile

    os.environ.update(ros_env(150 + os.getpid() % 50), PYTHONPATH=str(REPO))
    logdir = Path(tempfile.mkdtemp(prefix="bench_split_"))
    params = logdir / "params.yaml"
    params.write_text(
        "/**:\n  ros__parameters:\n    compressed: true\n"
        f"    input_width: {input_size[0]}\n    input_height: {input_size[1]}\n"
        f"    device: {device}\n"
    )
    rig = Rig(cameras)
    print(
        f"\n## end-to-end latency on this machine ({len(cameras)} views, 1920x1080 JPEG q90 in, "
        f"2D input {input_size[0]}x{input_size[1]}, {device}; one frame at a time, {warmup} "
        f"warm-up + {frames} measured; logs in {logdir})"
    )
    print("last image published -> PoseArray received, seconds")
    results: dict[str, list[float]] = {}
    base = time.time_ns()
    try:
        for phase, kind in enumerate(("single", "split")):
            procs = start_nodes(kind, cameras, params, model, logdir)
            try:
                end = time.monotonic() + STARTUP_TIMEOUT
                while not all(ready in log.read_text() for _, log, ready in procs):
                    dead = [str(log) for p, log, _ in procs if p.poll() is not None]
                    if dead or time.monotonic() > end:
                        raise RuntimeError(f"{kind}: nodes did not start ({dead or 'timeout'})")
                    time.sleep(0.5)
                rig.spin_until(
                    lambda: (
                        all(o[2].get_subscription_count() >= 1 for o in rig.out)
                        and rig.node.count_publishers("/light3dpose/poses") >= 1
                    ),
                    60,
                )
                time.sleep(2.0)  # the fusion node's discovery of the view nodes
                times = []
                for i in range(warmup + frames):
                    dt = rig.frame(base + (phase * 1000 + i) * 100_000_000)
                    if i >= warmup:
                        times.append(float("nan") if dt is None else dt)
                results[kind] = times
            finally:
                stop_nodes(procs)
    finally:
        rig.close()
    print(f"{'pipeline':10s} {'mean':>7s} {'median':>7s} {'min':>7s} {'max':>7s}  lost")
    for kind, times in results.items():
        t = np.array(times)
        ok = t[np.isfinite(t)]
        print(
            f"{kind:10s} {ok.mean():7.3f} {np.median(ok):7.3f} {ok.min():7.3f} {ok.max():7.3f}"
            f"  {int(np.sum(~np.isfinite(t)))}"
            if ok.size
            else f"{kind:10s} all lost"
        )
    if all(np.isfinite(results[k]).any() for k in results):
        ratio = np.nanmedian(results["split"]) / np.nanmedian(results["single"])
        print(f"split / single median latency: {ratio:.2f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--model",
        default="",
        help="volumetric checkpoint or 'identity' (default: the shipped model, else identity)",
    )
    parser.add_argument("--views", type=int, default=5, help="cameras in the latency run")
    parser.add_argument("--input", default="656x368", help="2D input WxH in the latency run")
    parser.add_argument("--frames", type=int, default=5, help="measured frames per pipeline")
    parser.add_argument("--warmup", type=int, default=2, help="unmeasured frames first")
    parser.add_argument("--skip", nargs="*", default=[], choices=["bytes", "accuracy", "latency"])
    args = parser.parse_args()
    from bench.machine import machine_line  # the CPU and its ISA first

    print(machine_line(), flush=True)
    model = args.model or default_model()
    if "bytes" not in args.skip or "accuracy" not in args.skip:
        import torch

        torch.set_num_threads(2)
    if "bytes" not in args.skip:
        bytes_per_frame(args.device, model)
    if "accuracy" not in args.skip:
        joint_accuracy(args.device, model)
    if "latency" not in args.skip:
        w, h = (int(x) for x in args.input.split("x"))
        latency(args.device, model, list(CAMERAS[: args.views]), (w, h), args.frames, args.warmup)
    return 0


if __name__ == "__main__":
    sys.exit(main())
