"""Bag tools' own costs (no inference): reading, and how `play` publishes.

    .venv/bin/python -m bench.bench_bags [--reps R]

Prints, for the built-in sample bag (50 messages: 960x540 JPEG CompressedImage + CameraInfo):
- reading: BagReader on the indexed bag vs the recovery scan (the path for a damaged MCAP), ms per
  pass and MB/s;
- publishing one message with rclpy: the stored CDR bytes (raw publishing, what `play` does) vs
  deserializing into an rclpy message first and publishing that, us per message, side by side,
  with the ratio; for a 960x540 JPEG and a 960x540 bgr8 Image.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample" / "panoptic_demo"


def timed(fn: Callable[[], object], reps: int) -> float:
    """Median wall time in ms of fn() over reps, after one warm-up call."""
    fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--device", default="cpu", help="ignored (no torch here)")
    args = parser.parse_args()
    from bench.machine import machine_line  # the CPU and its ISA first

    print(machine_line(), flush=True)

    from light3dpose_ros.bags.reader import BagReader, _McapScan

    size_mb = sum(p.stat().st_size for p in SAMPLE.glob("*.mcap")) / 1e6

    def indexed() -> int:
        with BagReader(SAMPLE) as r:
            return sum(len(m.data) for m in r.messages())

    def scan() -> int:
        return sum(
            len(m.data)
            for m in _McapScan(sorted(SAMPLE.glob("*.mcap"))).messages(
                {
                    "/cam_00_03/image_raw/compressed",
                    "/cam_00_06/image_raw/compressed",
                    "/cam_00_12/image_raw/compressed",
                    "/cam_00_13/image_raw/compressed",
                    "/cam_00_23/image_raw/compressed",
                    "/cam_00_03/camera_info",
                    "/cam_00_06/camera_info",
                    "/cam_00_12/camera_info",
                    "/cam_00_13/camera_info",
                    "/cam_00_23/camera_info",
                }
            )
        )

    assert indexed() == scan()
    t_idx, t_scan = timed(indexed, args.reps), timed(scan, args.reps)
    print(
        f"open + read sample bag ({size_mb:.1f} MB, 50 msgs)   rosbags indexed {t_idx:7.1f} ms "
        f"({size_mb / t_idx * 1e3:6.0f} MB/s)   recovery scan {t_scan:7.1f} ms "
        f"({size_mb / t_scan * 1e3:6.0f} MB/s)   scan/indexed {t_scan / t_idx:4.2f}"
    )

    import rclpy
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import CompressedImage, Image

    with BagReader(SAMPLE) as r:
        jpeg = next(m for m in r.messages(["/cam_00_03/image_raw/compressed"])).data
    img = Image(height=540, width=960, encoding="bgr8", step=960 * 3)
    img.data = np.random.default_rng(0).integers(0, 255, 960 * 540 * 3, dtype=np.uint8).tobytes()
    raw_img = serialize_message(img)
    os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
    rclpy.init()
    node = rclpy.create_node("bench_bags")
    n = 50
    print(f"{'publish (no subscriber)':32s} {'raw CDR us':>11s} {'deser+pub us':>13s} {'ratio':>6s}")
    for label, cls, data in (
        ("CompressedImage 960x540 JPEG", CompressedImage, jpeg),
        ("Image 960x540 bgr8", Image, raw_img),
    ):
        pub = node.create_publisher(cls, f"/bench/{cls.__name__.lower()}", 10)

        def raw(pub: Any = pub, data: bytes = data) -> None:
            for _ in range(n):
                pub.publish(data)

        def typed(pub: Any = pub, data: bytes = data, cls: type = cls) -> None:
            for _ in range(n):
                pub.publish(deserialize_message(data, cls))

        t_raw = timed(raw, args.reps) * 1e3 / n
        t_typed = timed(typed, args.reps) * 1e3 / n
        print(f"{label:32s} {t_raw:11.1f} {t_typed:13.1f} {t_typed / t_raw:6.1f}x ({len(data) / 1e3:.0f} kB)")
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
