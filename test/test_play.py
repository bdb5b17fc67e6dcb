"""`light3dpose play`: a bag into the live graph (real rclpy, separate processes, a unique
ROS_DOMAIN_ID per test), and the node answering a played bag."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import DEMO, shipped_model

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample" / "panoptic_demo"


def _env(domain: int) -> dict[str, str]:
    env = dict(
        os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1"
    )
    return env


def _play(domain: int, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "light3dpose_ros.cli", "play", *args],
        cwd=REPO,
        env=_env(domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


class _Listener:
    """Subscriptions in this process, in their own rclpy context on `domain`."""

    def __init__(self, domain: int) -> None:
        import rclpy

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("test_listener", context=self.context)
        self.got: dict[str, list[tuple[float, object]]] = {}

    def listen(self, topic: str, cls: type) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        got = self.got[topic] = []
        # reliable, deep: play and the node publish reliably, so nothing may be lost here
        self.node.create_subscription(
            cls,
            topic,
            lambda m: got.append((time.monotonic(), m)),
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE),
        )

    def spin_until(self, done, timeout: float) -> None:
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor(context=self.context)
        ex.add_node(self.node)
        end = time.monotonic() + timeout
        while time.monotonic() < end and not done():
            ex.spin_once(timeout_sec=0.05)
        ex.remove_node(self.node)

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


@pytest.fixture
def listener(monkeypatch):
    created = []
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    def make(domain: int) -> _Listener:
        created.append(_Listener(domain))
        return created[-1]

    yield make
    for item in created:
        item.close()


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_play_publishes_the_recorded_messages_with_their_spacing(listener, ros_domain):
    from sensor_msgs.msg import CameraInfo, CompressedImage

    domain = ros_domain
    lis = listener(domain)
    lis.listen("/cam_00_03/image_raw/compressed", CompressedImage)
    lis.listen("/cam_00_23/camera_info", CameraInfo)
    proc = _play(
        domain,
        str(SAMPLE),
        "--rate",
        "2",
        "--wait-for-subscribers",
        "20",
        "--topics",
        "/cam_00_03/image_raw/compressed",
        "/cam_00_23/camera_info",
    )
    lis.spin_until(
        lambda: (
            len(lis.got["/cam_00_03/image_raw/compressed"]) >= 5
            and len(lis.got["/cam_00_23/camera_info"]) >= 5
        ),
        timeout=60,
    )
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    assert "published 10 messages on 2 topics" in out
    images = lis.got["/cam_00_03/image_raw/compressed"]
    assert [_stamp(m) for _, m in images] == [1_700_000_000_000_000_000 + k * 200_000_000 for k in range(5)]
    import cv2

    first = cv2.imdecode(np.frombuffer(bytes(images[0][1].data), np.uint8), cv2.IMREAD_COLOR)
    assert first is not None and first.shape == (540, 960, 3)
    info = lis.got["/cam_00_23/camera_info"][0][1]
    assert (info.width, info.height, info.distortion_model) == (960, 540, "plumb_bob")
    # recorded spacing 0.8 s for 5 frames, at rate 2 = 0.4 s: never faster than that
    span = images[-1][0] - images[0][0]
    assert span >= 0.4 * 0.9, span


def test_play_loop_repeats_until_sigterm_and_skips_types_without_python_package(
    tmp_path, listener, ros_domain
):
    from visualization_msgs.msg import MarkerArray

    from light3dpose_ros.bags.outputs import ResultTopics
    from light3dpose_ros.bags.writer import BagWriter
    from light3dpose_ros.types import Skeleton3D

    bag = tmp_path / "results.mcap"
    results = ResultTopics()
    with BagWriter(bag) as w:
        results.declare(w)
        w.add_topic("/other", "nopkg_msgs/msg/Thing", ("ros2msg", "int32 x"))
        for k in range(3):
            person = Skeleton3D(np.random.default_rng(k).normal(size=(14, 3)), np.ones(14), 1.0, k)
            results.write(w, 1_000_000_000 + k * 100_000_000, [person])
            w.write("/other", 1_000_000_000 + k * 100_000_000, b"\x00\x01\x00\x00" + bytes(4))
    domain = ros_domain
    lis = listener(domain)
    lis.listen("/light3dpose/markers", MarkerArray)
    proc = _play(
        domain,
        str(bag),
        "--loop",
        "--wait-for-subscribers",
        "20",
        "--topics",
        "/light3dpose/markers",
        "/other",
    )
    lis.spin_until(lambda: len(lis.got["/light3dpose/markers"]) >= 7, timeout=60)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    got = lis.got["/light3dpose/markers"]
    assert len(got) >= 7  # more than two passes of 3
    stamps = [_stamp(m.markers[0]) for _, m in got]
    assert stamps[:6] == [1_000_000_000 + k * 100_000_000 for k in range(3)] * 2
    assert got[0][1].markers[0].ns == "person_0"
    # a type without an installed Python package: skipped with a warning, not a crash
    assert "/other: type nopkg_msgs/msg/Thing has no installed" in out


def test_the_node_answers_the_played_sample_bag(listener, tmp_path, ros_domain):
    """Live: the node in one process, `play` of the built-in sample in another; the node
    publishes PoseArray + MarkerArray stamped with the sample's set stamps (3 people each with
    the shipped model; before it exists the untrained baseline runs and only the flow is
    checked)."""
    from geometry_msgs.msg import PoseArray
    from visualization_msgs.msg import MarkerArray

    domain = ros_domain
    lis = listener(domain)
    lis.listen("/light3dpose/poses", PoseArray)
    lis.listen("/light3dpose/markers", MarkerArray)
    shipped = shipped_model() is not None
    real_rig = tmp_path / "real_rig.yaml"  # a config file given as node parameter
    real_rig.write_text("estimator:\n  decode: {min_score: 0.5}\n")
    node = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "light3dpose_ros.cli",
            "node",
            "--calibration",
            str(REPO / "sample" / "panoptic_demo.yaml"),
            "--model",
            "" if shipped else "identity",
            "--ros-args",
            "-p",
            "compressed:=true",
            "-p",
            "tracking:=false",
            "-p",
            f"config:={real_rig}",
        ],
        cwd=REPO,
        env=_env(domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        # a quarter of the recorded speed: the CPU node (about 1 s a set) answers several sets
        play = _play(domain, str(SAMPLE), "--rate", "0.25", "--wait-for-subscribers", "180")
        lis.spin_until(
            lambda: len(lis.got["/light3dpose/poses"]) >= 2 and len(lis.got["/light3dpose/markers"]) >= 2,
            timeout=300,
        )
        play_out, _ = play.communicate(timeout=60)
    finally:
        node.send_signal(signal.SIGTERM)
        node_out, _ = node.communicate(timeout=60)
    assert play.returncode == 0, play_out
    assert "published 50 messages on 10 topics" in play_out
    assert node.returncode == 0, node_out
    poses = [m for _, m in lis.got["/light3dpose/poses"]]
    markers = [m for _, m in lis.got["/light3dpose/markers"]]
    assert poses and markers, node_out
    bag_stamps = {1_700_000_000_000_000_000 + k * 200_000_000 for k in range(5)}
    assert {_stamp(m) for m in poses} <= bag_stamps
    assert all(m.header.frame_id == "world" for m in poses)
    if shipped:
        for m in markers:
            assert len({mk.ns for mk in m.markers if mk.action == 0}) == 3
        assert all(len(p.poses) >= 3 * 8 for p in poses)


def test_play_of_a_truncated_bag_publishes_what_is_left_and_says_where_it_stopped(tmp_path, ros_domain):
    from light3dpose_ros.bags.make_bag import BagOptions, make_bag
    from light3dpose_ros.calib.load import load_calibration

    data = DEMO
    if not data.is_dir():
        pytest.skip(f"real demo data not found at {data}")
    bag = tmp_path / "cut.mcap"
    make_bag(
        data,
        bag,
        load_calibration(data / "camera_parameters.json"),
        ["00_03"],
        BagOptions(scale=0.25, max_frames=4, compressed=False, chunk_size=1 << 18, rate=50.0),
    )
    os.truncate(bag, int(bag.stat().st_size * 0.6))
    proc = _play(ros_domain, str(bag))
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 1, out
    assert "damaged bag" in out and str(bag) in out and "intact up to byte" in out
    published = int(out.split("play: published ")[1].split()[0])
    assert 0 < published < 8
