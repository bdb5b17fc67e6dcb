"""The ROS 2 node end to end, with real rclpy in separate processes.

A publisher process (`light3dpose_ros.ros.fake_cameras`) sends the 5 demo views of Panoptic frame
00004500, downscaled, with CameraInfo, at 5 Hz with jittered stamps; the node runs in its own
process (`python -m light3dpose_ros.cli node ...`); this test listens to its outputs. Each test
uses its own ROS_DOMAIN_ID and localhost-only discovery.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import DEMO as DATA, shipped_model

ROOT = Path(__file__).resolve().parents[1]
CALIB = DATA / "camera_parameters.json"
CAMERAS = ["00_03", "00_06", "00_12", "00_13", "00_23"]
FRAME = "00004500"
SIZE = (480, 270)          # published image size (the demo is 1920x1080)
SIZE_3D = (960, 540)       # ... where the 3 people are counted (they are small in the views)
FASTDDS_PROFILE = ROOT / "config" / "fastdds_large_images.xml"  # raw images through shared memory
INPUT = (496, 280)         # 2D network input in the tests (default 656x368)
INPUT_3D = (656, 368)      # ... where the 3 people are counted
STARTUP_TIMEOUT = 240.0    # seconds: importing torch and building the models on a loaded CPU


# ------------------------------------------------------------------------------------------------
# Test side
# ------------------------------------------------------------------------------------------------
class Rig:
    """Publisher + node processes on a private ROS domain, and a listener in this process."""

    def __init__(self, tmp_path: Path, domain: int, cameras: list[str], node_args: list[str],
                 size: tuple[int, int] = SIZE) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray
        from rclpy.executors import SingleThreadedExecutor
        from visualization_msgs.msg import MarkerArray

        self.domain = domain
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain), PYTHONUNBUFFERED="1",
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", RCUTILS_COLORIZED_OUTPUT="0",
                   FASTRTPS_DEFAULT_PROFILES_FILE=str(FASTDDS_PROFILE))
        self.node_log = tmp_path / "node.log"
        self.pub_log = tmp_path / "publisher.err"
        self.node = subprocess.Popen(
            [sys.executable, "-m", "light3dpose_ros.cli", "node", *node_args],
            cwd=ROOT, env=env, stdout=self.node_log.open("w"), stderr=subprocess.STDOUT)
        self.publisher = subprocess.Popen(
            [sys.executable, "-m", "light3dpose_ros.ros.fake_cameras", "--calibration", str(CALIB),
             "--images", str(DATA), "--cameras", ",".join(cameras), "--frame", FRAME,
             "--size", f"{size[0]}x{size[1]}", "--rate", "5", "--jitter", "0.01"], cwd=ROOT, env=env,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.pub_log.open("w"),
            text=True)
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
        self.listener.create_subscription(PoseArray, "/light3dpose/poses",
                                          lambda m: self.poses.append((time.time(), m)), 10)
        self.listener.create_subscription(MarkerArray, "/light3dpose/markers",
                                          lambda m: self.markers.append((time.time(), m)), 10)
        self.listener.create_subscription(DiagnosticArray, "/diagnostics",
                                          lambda m: self.diagnostics.append(m), 10)

    def _read_frames(self) -> None:
        for line in self.publisher.stdout:
            if line.startswith("{"):
                self.frames.append(json.loads(line))

    def command(self, text: str) -> None:
        self.publisher.stdin.write(text + "\n")
        self.publisher.stdin.flush()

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


def node_args(cameras: list[str], model: str, *extra: str,
              net_input: tuple[int, int] = INPUT) -> list[str]:
    return ["--calibration", str(CALIB), "--cameras", ",".join(cameras), "--model", model,
            "--ros-args", "-p", f"input_width:={net_input[0]}", "-p",
            f"input_height:={net_input[1]}", *extra]


def stamp_of(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def people_in(markers_msg) -> int:
    return len({m.ns for m in markers_msg.markers if m.type == 7})   # SPHERE_LIST per person


@pytest.mark.integration
@pytest.mark.slow
def test_node_publishes_skeletons_and_goes_on_when_a_camera_stops(tmp_path: Path,
                                                                  ros_domain: int) -> None:
    model = shipped_model()
    # with the shipped model: images and network input large enough to count the 3 people
    rig = Rig(tmp_path, ros_domain, CAMERAS,
              node_args(CAMERAS, str(model) if model else "identity", "-p", "min_cameras:=4",
                        net_input=INPUT_3D if model else INPUT),
              size=SIZE_3D if model else SIZE)
    try:
        rig.spin_until(lambda: len(rig.poses) >= 4, STARTUP_TIMEOUT, "4 results from 5 cameras")
        before = len(rig.poses)
        stop_wall = time.time()
        rig.command("stop 00_23")
        rig.spin_until(lambda: rig.frames and "00_23" not in rig.frames[-1]["stamps"], 10,
                       "the publisher to stop camera 00_23")
        last_with_23 = max(f["stamps"]["00_23"] for f in rig.frames if "00_23" in f["stamps"])
        rig.spin_until(lambda: sum(1 for _, m in rig.poses if stamp_of(m) > last_with_23) >= 2,
                       120, "2 results from 4 cameras after one stopped")
        rig.spin_until(lambda: rig.diagnostics and
                       int(rig.diag().get("partial_sets_processed", 0)) > 0 and
                       "00_23" in rig.diag().get("silent_cameras", ""), 30,
                       "diagnostics reporting partial sets and the silent camera")

        published = rig.published_stamps()
        pose_stamps = [stamp_of(m) for _, m in rig.poses]
        marker_stamps = {stamp_of(m.markers[0]) for _, m in rig.markers if m.markers}
        assert all(m.header.frame_id == "world" for _, m in rig.poses)
        assert set(pose_stamps) <= published, "output stamps must be the synchronized sets'"
        assert marker_stamps <= set(pose_stamps), "MarkerArray and PoseArray share each set's stamp"
        # a set's stamp is its newest image's stamp: full sets give their frame's maximum
        newest = {max(f["stamps"].values()) for f in rig.frames if len(f["stamps"]) == 5}
        assert any(s in newest for s in pose_stamps)
        diag = rig.diag()
        periods = [{kv.key: float(kv.value) for kv in m.status[0].values
                    if kv.key in ("fps", "latency_ms_mean", "latency_ms_max")}
                   for m in rig.diagnostics]
        busy = [p for p in periods if p["fps"] > 0]
        assert busy, f"no diagnostics period with a result: {periods}"
        assert all(0 < p["latency_ms_mean"] <= p["latency_ms_max"] for p in busy), busy
        assert all(p == {"fps": 0.0, "latency_ms_mean": 0.0, "latency_ms_max": 0.0}
                   for p in periods if p["fps"] == 0), periods
        assert int(diag["sync_sets"]) + int(diag["sync_partial_sets"]) >= 2
        assert int(diag["sets_processed"]) >= before
        assert rig.stop_node(signal.SIGINT) == 0
        assert "Traceback" not in rig.log()
        # people per result from 5 views, after the tracker's birth frames (2 by default)
        counts = [people_in(m) for t, m in rig.markers if t < stop_wall][2:]
    finally:
        rig.close()
    if model is None:
        pytest.skip("everything else passed; the 3-people check needs the shipped model "
                    "(light3dpose_ros/models/*.pt), not there yet")
    assert counts and np.median(counts) == 3, f"people per result: {counts}"


@pytest.mark.integration
def test_bad_inputs_are_counted_warned_once_and_never_kill_the_node(tmp_path: Path,
                                                                    ros_domain: int) -> None:
    cams = ["00_12", "00_13"]
    rig = Rig(tmp_path, ros_domain, cams, node_args(cams + ["not_a_camera"], "identity",
                                        "-p", "warn_interval:=300.0", "-p", "tracking:=false"))
    try:
        rig.spin_until(lambda: len(rig.poses) >= 1, STARTUP_TIMEOUT, "a first result")
        rig.command("bad 00_12 10")
        time.sleep(1.0)
        rig.command("bad 00_12 10")
        burst_end = time.time_ns()
        rig.spin_until(lambda: any(stamp_of(m) > burst_end for _, m in rig.poses), 120,
                       "a result after the bad inputs")
        rig.spin_until(lambda: rig.diagnostics and
                       int(rig.diag().get("rejected_camera_info", 0)) >= 2, 30,
                       "diagnostics counting the bad inputs")
        diag = rig.diag()
        for kind in ("encoding", "step", "size", "truncated", "camera_info"):
            assert int(diag.get(f"rejected_{kind}", 0)) >= 2, (kind, diag)
        assert diag["cameras_missing_from_calibration"] == "1"
        assert rig.stop_node(signal.SIGTERM) == 0
        log = rig.log()
        assert "'not_a_camera' is not in the calibration" in log
        for kind, pattern in [("encoding", r"/cam_00_12/image_raw: .*unsupported encoding '32FC1'"),
                              ("step", r"/cam_00_12/image_raw: .*step 10 too small"),
                              ("size", r"/cam_00_12/image_raw: .*bad image size 0x48"),
                              ("truncated", r"/cam_00_12/image_raw: .*truncated data"),
                              ("camera_info", r"/cam_00_12/camera_info: .*K must be 9 finite")]:
            assert len(re.findall(pattern, log)) == 1, f"{kind}: warned {re.findall(pattern, log)}"
        assert "Traceback" not in log
    finally:
        rig.close()


# ------------------------------------------------------------------------------------------------
# Pieces of the node that need no ROS graph
# ------------------------------------------------------------------------------------------------
def test_shipped_node_yaml_holds_the_declared_defaults() -> None:
    import yaml

    from light3dpose_ros.ros.node import PARAMETERS, NodeSettings
    from light3dpose_ros.ros.params import settings
    params = yaml.safe_load((ROOT / "config" / "node.yaml").read_text())["light3dpose"][
        "ros__parameters"]
    assert params == {k: d for k, (d, _) in PARAMETERS.items()}
    s = settings(NodeSettings, params)
    assert s.cameras == [] and s.space_center == [] and s.min_cameras == 0


def test_settings_parse_lists_and_reject_bad_values() -> None:
    from light3dpose_ros.config import ConfigError
    from light3dpose_ros.ros.node import PARAMETERS, NodeSettings
    from light3dpose_ros.ros.params import settings
    base = {k: d for k, (d, _) in PARAMETERS.items()}
    s = settings(NodeSettings, dict(base, cameras="a, b,c", space_center=[0, 1, 2], slop=1))
    assert s.cameras == ["a", "b", "c"] and s.space_center == [0.0, 1.0, 2.0] and s.slop == 1.0
    with pytest.raises(ConfigError, match="'space_size': expected 3 numbers"):
        settings(NodeSettings, dict(base, space_size=[1.0, 2.0]))
    with pytest.raises(ConfigError, match="'pose_array_missing'"):
        settings(NodeSettings, dict(base, pose_array_missing="zero"))


def test_pose_array_missing_takes_a_yaml_nan_and_names_its_values() -> None:
    """An unquoted `nan` in a params file or after -p reaches the node as a float NaN."""
    from light3dpose_ros.config import ConfigError
    from light3dpose_ros.ros.node import PARAMETERS, NodeSettings
    from light3dpose_ros.ros.params import settings
    base = {k: d for k, (d, _) in PARAMETERS.items()}
    assert settings(NodeSettings, dict(base, pose_array_missing=float("nan"))
                    ).pose_array_missing == "nan"
    for value in ("skip", "nan"):
        assert settings(NodeSettings, dict(base, pose_array_missing=value)).pose_array_missing \
            == value
    for bad in (0.5, float("inf"), 1, True, "NaN", ""):
        with pytest.raises(ConfigError,
                           match="^parameter 'pose_array_missing': expected skip or nan, got "):
            settings(NodeSettings, dict(base, pose_array_missing=bad))


@pytest.mark.integration
@pytest.mark.parametrize("value, quote", [("nan", ""), (".nan", ""), ("nan", '"')])
def test_node_starts_with_pose_array_missing_nan_from_a_params_file(
        tmp_path: Path, ros_domain: int, value: str, quote: str) -> None:
    """The params file's pose_array_missing passes the parameter checks (the node then stops at
    the next set-up step, an unknown camera, with its one-line error and no traceback)."""
    params = tmp_path / "params.yaml"
    params.write_text(f"light3dpose:\n  ros__parameters:\n"
                      f"    pose_array_missing: {quote}{value}{quote}\n")
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run([sys.executable, "-m", "light3dpose_ros.cli", "node", "--calibration",
                           str(CALIB), "--cameras", "nope", "--params-file", str(params)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out
    assert "none of the cameras ['nope'] is in" in out and "pose_array_missing" not in out
    assert "Traceback" not in out


_SPIN_SCRIPT = """
import argparse, sys, time
from rclpy.node import Node
from std_msgs.msg import String
from light3dpose_ros.ros.common import spin

class Busy(Node):
    def __init__(self):
        super().__init__("spin_test")
        self.pub = self.create_publisher(String, "spin_test", 1)
        self.create_timer(0.05, self.tick)
    def close(self):
        pass
    def tick(self):
        if sys.argv[1] == "raise":
            raise ValueError("a callback failed")
        print("in the callback", flush=True)
        time.sleep(1.0)                       # the signal comes now
        self.pub.publish(String(data="late"))
        time.sleep(30.0)

args = argparse.Namespace(params_file="", calibration="", cameras="", model="", device="",
                          ros_args=[])
sys.exit(spin(Busy, args, "test"))
"""


@pytest.mark.integration
def test_sigterm_during_a_publishing_callback_is_a_clean_exit(ros_domain: int) -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-c", _SPIN_SCRIPT, "publish"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout is not None and "in the callback" in proc.stdout.readline()
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, out          # was RCLError "publisher's context is invalid"
    assert "Traceback" not in out
    # an error while the node runs still reaches the caller
    failed = subprocess.run([sys.executable, "-c", _SPIN_SCRIPT, "raise"], env=env,
                            capture_output=True, text=True, timeout=60)
    assert failed.returncode != 0 and "a callback failed" in failed.stderr


def test_command_line_options_become_ros_arguments() -> None:
    import argparse

    from light3dpose_ros.ros.node import add_arguments, ros_arguments
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args, rest = parser.parse_known_args(["--calibration", "c.yaml", "--ros-args", "-p",
                                          "slop:=0.1", "--model", "identity"])
    args.ros_args = rest
    assert ros_arguments(args) == ["light3dpose", "--ros-args", "-p", "slop:=0.1", "--ros-args",
                                   "-p", "calibration:=c.yaml", "-p", "model:=identity"]


@pytest.mark.parametrize("args, message", [
    (["--calibration", "/nonexistent/rig.yaml"], "/nonexistent/rig.yaml: calibration file not found"),
    (["--calibration", str(CALIB), "--ros-args", "-p", "slop:=fast"],
     "key 'slop': expected float, got 'fast'"),
    (["--calibration", str(CALIB), "--cameras", "nope"], "none of the cameras ['nope'] is in"),
    (["--calibration", str(CALIB), "--ros-args", "-p", "pose_array_missing:=0.5"],
     "parameter 'pose_array_missing': expected skip or nan, got 0.5"),
])
@pytest.mark.integration
def test_setup_errors_exit_with_a_clear_message(tmp_path: Path, ros_domain: int, args: list[str],
                                                message: str) -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run([sys.executable, "-m", "light3dpose_ros.cli", "node", *args], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert message in proc.stdout + proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
