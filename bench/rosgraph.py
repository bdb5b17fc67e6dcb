"""What the ROS benchmarks share (bench_node.py, bench_soak.py, bench_split.py): the environment
of a graph on this machine alone, the commands of the node and the fake cameras, and ending
their process graph."""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "config" / "fastdds_large_images.xml"  # raw images through shared memory


def ros_env(domain: int) -> dict[str, str]:
    """The variables of a graph that stays on this machine: its own ROS domain, localhost
    discovery, the DDS profile for large images, and unbuffered Python output."""
    return {
        "ROS_DOMAIN_ID": str(domain),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "FASTRTPS_DEFAULT_PROFILES_FILE": str(PROFILE),
        "PYTHONUNBUFFERED": "1",
    }


def node_command(
    calibration: Path, cameras: Sequence[str], options: Sequence[str], params: Mapping[str, str]
) -> list[str]:
    """`light3dpose node` for these cameras, with further command-line options and ROS
    parameters (name -> value, passed in this order)."""
    ros_args = [arg for name, value in params.items() for arg in ("-p", f"{name}:={value}")]
    return [
        sys.executable,
        "-m",
        "light3dpose_ros.cli",
        "node",
        "--calibration",
        str(calibration),
        "--cameras",
        ",".join(cameras),
        *options,
        "--ros-args",
        *ros_args,
    ]


def cameras_command(
    calibration: Path, images: Path, cameras: Sequence[str], frame: str, size: str, rate: float
) -> list[str]:
    """`ros.fake_cameras` publishing one frame per camera from images, resized to size (WxH),
    at rate Hz; it takes commands on its stdin."""
    return [
        sys.executable,
        "-m",
        "light3dpose_ros.ros.fake_cameras",
        "--calibration",
        str(calibration),
        "--images",
        str(images),
        "--cameras",
        ",".join(cameras),
        "--frame",
        frame,
        "--size",
        size,
        "--rate",
        str(rate),
    ]


def stop_graph(procs: Sequence[subprocess.Popen], executor: Any, listener: Any, context: Any) -> None:
    """SIGINT to the node and camera processes (a clean ROS shutdown), kill what has not ended
    after 20 s, then shut the listener's executor, node and context down."""
    for proc in procs:
        proc.send_signal(signal.SIGINT)
    for proc in procs:
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
    executor.shutdown()
    listener.destroy_node()
    context.try_shutdown()
