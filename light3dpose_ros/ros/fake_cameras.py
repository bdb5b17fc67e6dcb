"""A stand-in camera rig: still images published as live Image + CameraInfo topics.

    python -m light3dpose_ros.ros.fake_cameras --calibration CALIB --images DIR \\
        --cameras 00_03,00_06 --frame 00004500 [--size 480x270] [--rate 5] [--jitter 0.01]

Each camera's image `DIR/<camera>/<camera>_<frame>.jpg` (the panoptic_demo layout; see
--pattern) is resized to --size and published at --rate Hz on the topics the node uses by default
(`msgs.names.camera_topics`), every camera with its own stamp jittered by up to +-jitter
seconds, and CameraInfo scaled to the published size.
After each frame one JSON line goes to stdout: {"frame", "stamps": {camera: ns}, "sent_ns"}.
Commands on stdin: `stop CAMERA` (that camera goes silent), `bad CAMERA N` (N of each bad input
on its topics: wrong encoding, step too small, width 0, truncated data, NaN in CameraInfo K),
`clock CAMERA SECONDS` (that camera's stamps shifted by SECONDS from now on; 0 = back).
For trying the node without cameras, its tests and bench/bench_node.py.
"""

from __future__ import annotations

import argparse
import json
import queue
import random
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import ExternalShutdownException
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image

from ..calib.load import load_calibration
from ..msgs.names import camera_topics
from ..msgs.sensor import bgr_to_image, camera_to_info
from ..msgs.stamps import ns_to_stamp
from .messages import rclpy_factory


def bad_messages(image: np.ndarray, info: CameraInfo, stamp: int) -> tuple[list[Image], CameraInfo]:
    """One of each bad Image (wrong encoding, step too small, width 0, truncated data) and a
    CameraInfo with NaN in K."""
    small, make = image[:48, :64], rclpy_factory()
    wrong, step, zero, cut = (bgr_to_image(make, small, stamp, "bad") for _ in range(4))
    wrong.encoding = "32FC1"  # depth: no meaning for us (refused)
    step.step = 10
    zero.width = 0
    cut.data = cut.data[:-100]
    nan = CameraInfo(
        header=info.header,
        width=info.width,
        height=info.height,
        distortion_model="plumb_bob",
        d=list(info.d),
        k=list(info.k),
    )
    nan.k[4] = float("nan")
    return [wrong, step, zero, cut], nan


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--calibration", required=True)
    parser.add_argument("--images", required=True, help="folder with one sub-folder per camera")
    parser.add_argument("--cameras", required=True, help="comma-separated camera names")
    parser.add_argument("--frame", required=True, help="frame id in the file names")
    parser.add_argument("--pattern", default="{camera}/{camera}_{frame}.jpg")
    parser.add_argument("--size", default="", help="WxH to publish (default: the image's size)")
    parser.add_argument("--rate", type=float, default=5.0, help="frames per second")
    parser.add_argument("--jitter", type=float, default=0.01, help="stamp jitter, +- seconds")
    parser.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> int:
    calib = load_calibration(args.calibration)
    cams = [c for c in args.cameras.split(",") if c]
    rclpy.init(args=["fake_cameras", *getattr(args, "ros_args", [])])
    node = rclpy.create_node("fake_cameras")
    images, infos, pubs = {}, {}, {}
    make = rclpy_factory()
    for name in cams:
        path = Path(args.images) / args.pattern.format(camera=name, frame=args.frame)
        img = cv2.imread(str(path))
        if img is None:
            raise SystemExit(f"fake_cameras: cannot read {path}")
        if args.size:
            w, h = (int(x) for x in args.size.lower().split("x"))
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
        images[name] = img
        cam = calib.cameras[name].scaled(img.shape[1], img.shape[0])
        infos[name] = camera_to_info(make, cam, 0, name)
        image_topic, info_topic = camera_topics(name, compressed=False)
        pubs[name] = (
            node.create_publisher(Image, image_topic, qos_profile_sensor_data),
            node.create_publisher(CameraInfo, info_topic, qos_profile_sensor_data),
        )
    commands: queue.Queue[list[str]] = queue.Queue()

    def read_commands() -> None:
        for line in sys.stdin:
            commands.put(line.split())

    threading.Thread(target=read_commands, daemon=True).start()
    rng = random.Random(args.seed)
    jitter = int(args.jitter * 1e9)
    stopped: set[str] = set()
    clock: dict[str, int] = {}  # camera -> stamp offset (ns)
    frame = 0
    try:
        next_t = time.monotonic()
        while rclpy.ok():
            bad: list[tuple[str, int]] = []
            while not commands.empty():
                cmd = commands.get()
                if len(cmd) == 2 and cmd[0] == "stop":
                    stopped.add(cmd[1])
                elif len(cmd) == 3 and cmd[0] == "bad":
                    bad.append((cmd[1], int(cmd[2])))
                elif len(cmd) == 3 and cmd[0] == "clock":
                    clock[cmd[1]] = int(float(cmd[2]) * 1e9)
            base = time.time_ns()
            stamps = {}
            for name in cams:
                if name in stopped:
                    continue
                stamps[name] = stamp = base + rng.randint(-jitter, jitter) + clock.get(name, 0)
                infos[name].header.stamp = ns_to_stamp(stamp, Time)
                pubs[name][1].publish(infos[name])
                pubs[name][0].publish(bgr_to_image(make, images[name], stamp, name))
            for name, count in bad:
                wrong, nan = bad_messages(images[name], infos[name], base)
                for _ in range(count):
                    for msg in wrong:
                        pubs[name][0].publish(msg)
                    pubs[name][1].publish(nan)
                    time.sleep(0.01)
            print(json.dumps({"frame": frame, "stamps": stamps, "sent_ns": time.time_ns()}), flush=True)
            frame += 1
            next_t += 1.0 / args.rate
            rclpy.spin_once(node, timeout_sec=max(0.0, next_t - time.monotonic()))
    except (KeyboardInterrupt, ExternalShutdownException, BrokenPipeError):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(
        prog="python -m light3dpose_ros.ros.fake_cameras", description=__doc__.splitlines()[0]
    )
    add_arguments(parser)
    args, ros_args = parser.parse_known_args()
    args.ros_args = ros_args
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
