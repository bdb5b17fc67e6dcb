"""The ROS 2 node end to end, with real rclpy in separate processes.

A publisher process (`light3dpose_ros.ros.fake_cameras`) sends the 5 demo views of Panoptic frame
00004500, downscaled, with CameraInfo, at 5 Hz with jittered stamps; the node runs in its own
process (`python -m light3dpose_ros.cli node ...`); this test listens to its outputs. Each test
uses its own ROS_DOMAIN_ID and localhost-only discovery.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import shipped_model
from node_rig import CALIB, CAMERAS, INPUT, ROOT, SIZE, STARTUP_TIMEOUT, Rig, node_args, stamp_of

SIZE_3D = (960, 540)  # published image size where the 3 people are counted (small at SIZE)
INPUT_3D = (656, 368)  # 2D network input where the 3 people are counted


def people_in(markers_msg) -> int:
    return len({m.ns for m in markers_msg.markers if m.type == 7})  # SPHERE_LIST per person


@pytest.mark.integration
@pytest.mark.slow
def test_node_publishes_skeletons_and_goes_on_when_a_camera_stops(tmp_path: Path, ros_domain: int) -> None:
    model = shipped_model()
    # with the shipped model: images and network input large enough to count the 3 people
    rig = Rig(
        tmp_path,
        ros_domain,
        CAMERAS,
        node_args(
            CAMERAS,
            str(model) if model else "identity",
            "-p",
            "min_cameras:=4",
            net_input=INPUT_3D if model else INPUT,
        ),
        size=SIZE_3D if model else SIZE,
    )
    try:
        rig.spin_until(lambda: len(rig.poses) >= 4, STARTUP_TIMEOUT, "4 results from 5 cameras")
        before = len(rig.poses)
        stop_wall = time.time()
        rig.command("stop 00_23")
        rig.spin_until(
            lambda: rig.frames and "00_23" not in rig.frames[-1]["stamps"],
            10,
            "the publisher to stop camera 00_23",
        )
        last_with_23 = max(f["stamps"]["00_23"] for f in rig.frames if "00_23" in f["stamps"])
        rig.spin_until(
            lambda: sum(1 for _, m in rig.poses if stamp_of(m) > last_with_23) >= 2,
            120,
            "2 results from 4 cameras after one stopped",
        )
        rig.spin_until(
            lambda: (
                rig.diagnostics
                and int(rig.diag().get("partial_sets_processed", 0)) > 0
                and "00_23" in rig.diag().get("silent_cameras", "")
            ),
            30,
            "diagnostics reporting partial sets and the silent camera",
        )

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
        periods = [
            {
                kv.key: float(kv.value)
                for kv in m.status[0].values
                if kv.key in ("fps", "latency_ms_mean", "latency_ms_max")
            }
            for m in rig.diagnostics
        ]
        busy = [p for p in periods if p["fps"] > 0]
        assert busy, f"no diagnostics period with a result: {periods}"
        assert all(0 < p["latency_ms_mean"] <= p["latency_ms_max"] for p in busy), busy
        assert all(
            p == {"fps": 0.0, "latency_ms_mean": 0.0, "latency_ms_max": 0.0} for p in periods if p["fps"] == 0
        ), periods
        assert int(diag["sync_sets"]) + int(diag["sync_partial_sets"]) >= 2
        assert int(diag["sets_processed"]) >= before
        assert rig.stop_node(signal.SIGINT) == 0
        assert "Traceback" not in rig.log()
        # people per result from 5 views, after the tracker's birth frames (2 by default)
        counts = [people_in(m) for t, m in rig.markers if t < stop_wall][2:]
    finally:
        rig.close()
    if model is None:
        pytest.skip(
            "everything else passed; the 3-people check needs the shipped model "
            "(light3dpose_ros/shipped/*.pt), not there yet"
        )
    assert counts and np.median(counts) == 3, f"people per result: {counts}"


@pytest.mark.integration
def test_bad_inputs_are_counted_warned_once_and_never_kill_the_node(tmp_path: Path, ros_domain: int) -> None:
    cams = ["00_12", "00_13"]
    rig = Rig(
        tmp_path,
        ros_domain,
        cams,
        node_args([*cams, "not_a_camera"], "identity", "-p", "warn_interval:=300.0", "-p", "tracking:=false"),
    )
    try:
        rig.spin_until(lambda: len(rig.poses) >= 1, STARTUP_TIMEOUT, "a first result")
        rig.command("bad 00_12 10")
        time.sleep(1.0)
        rig.command("bad 00_12 10")
        burst_end = time.time_ns()
        rig.spin_until(
            lambda: any(stamp_of(m) > burst_end for _, m in rig.poses), 120, "a result after the bad inputs"
        )
        rig.spin_until(
            lambda: rig.diagnostics and int(rig.diag().get("rejected_camera_info", 0)) >= 2,
            30,
            "diagnostics counting the bad inputs",
        )
        diag = rig.diag()
        for kind in ("encoding", "step", "size", "truncated", "camera_info"):
            assert int(diag.get(f"rejected_{kind}", 0)) >= 2, (kind, diag)
        assert diag["cameras_missing_from_calibration"] == "1"
        assert rig.stop_node(signal.SIGTERM) == 0
        log = rig.log()
        assert "'not_a_camera' is not in the calibration" in log
        for kind, pattern in [
            ("encoding", r"/cam_00_12/image_raw: .*unsupported encoding '32FC1'"),
            ("step", r"/cam_00_12/image_raw: .*step 10 too small"),
            ("size", r"/cam_00_12/image_raw: .*bad image size 0x48"),
            ("truncated", r"/cam_00_12/image_raw: .*truncated data"),
            ("camera_info", r"/cam_00_12/camera_info: .*K must be 9 finite"),
        ]:
            assert len(re.findall(pattern, log)) == 1, f"{kind}: warned {re.findall(pattern, log)}"
        assert "Traceback" not in log
    finally:
        rig.close()


# ------------------------------------------------------------------------------------------------
# Pieces of the node that need no ROS graph
# ------------------------------------------------------------------------------------------------
def test_settings_parse_lists_and_reject_bad_values() -> None:
    from light3dpose_ros.config import ConfigError
    from light3dpose_ros.ros.params import NodeSettings, declarations, settings

    base = {k: d for k, (d, _) in declarations(NodeSettings).items()}
    s = settings(NodeSettings, dict(base, cameras="a, b,c", space_center=[0, 1, 2], slop=1))
    assert s.cameras == ["a", "b", "c"] and s.space_center == [0.0, 1.0, 2.0] and s.slop == 1.0
    with pytest.raises(ConfigError, match="'space_size': expected 3 numbers"):
        settings(NodeSettings, dict(base, space_size=[1.0, 2.0]))
    with pytest.raises(ConfigError, match="'pose_array_missing'"):
        settings(NodeSettings, dict(base, pose_array_missing="zero"))


def test_pose_array_missing_takes_a_yaml_nan_and_names_its_values() -> None:
    """An unquoted `nan` in a params file or after -p reaches the node as a float NaN."""
    from light3dpose_ros.config import ConfigError
    from light3dpose_ros.ros.params import NodeSettings, declarations, settings

    base = {k: d for k, (d, _) in declarations(NodeSettings).items()}
    assert settings(NodeSettings, dict(base, pose_array_missing=float("nan"))).pose_array_missing == "nan"
    for value in ("skip", "nan"):
        assert settings(NodeSettings, dict(base, pose_array_missing=value)).pose_array_missing == value
    for bad in (0.5, float("inf"), 1, True, "NaN", ""):
        with pytest.raises(
            ConfigError,
            match=r"^node parameters: key 'pose_array_missing': "
            "expected skip or nan, got ",
        ):
            settings(NodeSettings, dict(base, pose_array_missing=bad))


@pytest.mark.integration
@pytest.mark.parametrize("value, quote", [("nan", ""), (".nan", ""), ("nan", '"')])
def test_node_starts_with_pose_array_missing_nan_from_a_params_file(
    tmp_path: Path, ros_domain: int, value: str, quote: str
) -> None:
    """The params file's pose_array_missing passes the parameter checks (the node then stops at
    the next set-up step, an unknown camera, with its one-line error and no traceback)."""
    params = tmp_path / "params.yaml"
    params.write_text(f"light3dpose:\n  ros__parameters:\n    pose_array_missing: {quote}{value}{quote}\n")
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "light3dpose_ros.cli",
            "node",
            "--calibration",
            str(CALIB),
            "--cameras",
            "nope",
            "--params-file",
            str(params),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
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
    proc = subprocess.Popen(
        [sys.executable, "-c", _SPIN_SCRIPT, "publish"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert proc.stdout is not None and "in the callback" in proc.stdout.readline()
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, out  # no RCLError "publisher's context is invalid"
    assert "Traceback" not in out
    # an error while the node runs still reaches the caller
    failed = subprocess.run(
        [sys.executable, "-c", _SPIN_SCRIPT, "raise"], env=env, capture_output=True, text=True, timeout=60
    )
    assert failed.returncode != 0 and "a callback failed" in failed.stderr


def test_command_line_options_become_ros_arguments() -> None:
    import argparse

    from light3dpose_ros.ros.node import add_arguments, ros_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args, rest = parser.parse_known_args(
        ["--calibration", "c.yaml", "--ros-args", "-p", "slop:=0.1", "--model", "identity"]
    )
    args.ros_args = rest
    assert ros_arguments(args) == [
        "light3dpose",
        "--ros-args",
        "-p",
        "slop:=0.1",
        "--ros-args",
        "-p",
        "calibration:=c.yaml",
        "-p",
        "model:=identity",
    ]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--calibration", "/nonexistent/rig.yaml"], "/nonexistent/rig.yaml: calibration file not found"),
        (
            ["--calibration", str(CALIB), "--ros-args", "-p", "slop:=fast"],
            "key 'slop': expected float, got 'fast'",
        ),
        (["--calibration", str(CALIB), "--cameras", "nope"], "none of the cameras ['nope'] is in"),
        (
            ["--calibration", str(CALIB), "--ros-args", "-p", "pose_array_missing:=0.5"],
            "key 'pose_array_missing': expected skip or nan, got 0.5",
        ),
    ],
)
@pytest.mark.integration
def test_setup_errors_exit_with_a_clear_message(
    tmp_path: Path, ros_domain: int, args: list[str], message: str
) -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run(
        [sys.executable, "-m", "light3dpose_ros.cli", "node", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert message in proc.stdout + proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
