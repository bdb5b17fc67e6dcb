"""The fake rig of the node tests: the demo cameras published by `ros.fake_cameras` and the node
in processes of their own on a private ROS domain, their outputs heard in this process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import DEMO as DATA

ROOT = Path(__file__).resolve().parents[1]
CALIB = DATA / "camera_parameters.json"
CAMERAS = ["00_03", "00_06", "00_12", "00_13", "00_23"]
FRAME = "00004500"
SIZE = (480, 270)  # published image size (the demo is 1920x1080)
FASTDDS_PROFILE = ROOT / "config" / "fastdds_large_images.xml"  # raw images through shared memory
INPUT = (496, 280)  # 2D network input in the tests (default 656x368)
STARTUP_TIMEOUT = 240.0  # seconds: importing torch and building the models on a loaded CPU


class Rig:
    """Publisher + node processes on a private ROS domain, and a listener in this process."""

    def __init__(
        self,
        tmp_path: Path,
        domain: int,
        cameras: list[str],
        node_args: list[str],
        size: tuple[int, int] = SIZE,
    ) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray
        from rclpy.executors import SingleThreadedExecutor
        from visualization_msgs.msg import MarkerArray

        self.domain = domain
        env = dict(
            os.environ,
            ROS_DOMAIN_ID=str(self.domain),
            PYTHONUNBUFFERED="1",
            ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
            RCUTILS_COLORIZED_OUTPUT="0",
            FASTRTPS_DEFAULT_PROFILES_FILE=str(FASTDDS_PROFILE),
        )
        self.node_log = tmp_path / "node.log"
        self.pub_log = tmp_path / "publisher.err"
        self.node = subprocess.Popen(
            [sys.executable, "-m", "light3dpose_ros.cli", "node", *node_args],
            cwd=ROOT,
            env=env,
            stdout=self.node_log.open("w"),
            stderr=subprocess.STDOUT,
        )
        self.publisher = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "light3dpose_ros.ros.fake_cameras",
                "--calibration",
                str(CALIB),
                "--images",
                str(DATA),
                "--cameras",
                ",".join(cameras),
                "--frame",
                FRAME,
                "--size",
                f"{size[0]}x{size[1]}",
                "--rate",
                "5",
                "--jitter",
                "0.01",
            ],
            cwd=ROOT,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self.pub_log.open("w"),
            text=True,
        )
        assert self.publisher.stdin is not None and self.publisher.stdout is not None  # pipes
        self._commands, self._frame_lines = self.publisher.stdin, self.publisher.stdout
        self.frames: list[dict] = []
        threading.Thread(target=self._read_frames, daemon=True).start()
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=self.domain)
        self.listener = rclpy.create_node("test_listener", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.listener)
        self.poses: list = []
        self.markers: list = []
        self.diagnostics: list = []
        self.listener.create_subscription(
            PoseArray, "/light3dpose/poses", lambda m: self.poses.append((time.time(), m)), 10
        )
        self.listener.create_subscription(
            MarkerArray, "/light3dpose/markers", lambda m: self.markers.append((time.time(), m)), 10
        )
        self.listener.create_subscription(
            DiagnosticArray, "/diagnostics", lambda m: self.diagnostics.append(m), 10
        )

    def _read_frames(self) -> None:
        for line in self._frame_lines:
            if line.startswith("{"):
                self.frames.append(json.loads(line))

    def command(self, text: str) -> None:
        self._commands.write(text + "\n")
        self._commands.flush()

    def spin_until(self, cond, timeout: float, what: str) -> None:
        end = time.time() + timeout
        while time.time() < end:
            self.executor.spin_once(timeout_sec=0.1)
            if cond():
                return
            assert self.node.poll() is None, f"node exited ({self.node.returncode}):\n{self.log()}"
        pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}\n{self.log()[-4000:]}")

    def log(self) -> str:
        return self.node_log.read_text()

    def diag(self) -> dict[str, str]:
        """Key-values of the newest diagnostics message."""
        return {kv.key: kv.value for kv in self.diagnostics[-1].status[0].values}

    def published_stamps(self) -> set[int]:
        return {s for f in list(self.frames) for s in f["stamps"].values()}

    def stop_node(self, sig: int) -> int:
        self.node.send_signal(sig)
        try:
            return self.node.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.node.kill()
            pytest.fail(f"node did not stop within 30 s of signal {sig}\n{self.log()[-3000:]}")

    def close(self) -> None:
        for proc in (self.publisher, self.node):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in (self.publisher, self.node):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        self.executor.shutdown()
        self.listener.destroy_node()
        self.ctx.try_shutdown()


def node_args(cameras: list[str], model: str, *extra: str, net_input: tuple[int, int] = INPUT) -> list[str]:
    return [
        "--calibration",
        str(CALIB),
        "--cameras",
        ",".join(cameras),
        "--model",
        model,
        "--ros-args",
        "-p",
        f"input_width:={net_input[0]}",
        "-p",
        f"input_height:={net_input[1]}",
        *extra,
    ]


def stamp_of(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
