"""Live `~/skeletons`: the node answers a played bag with light3dpose_msgs/Skeleton3DArray, read
by a downstream subscriber in its own process (the node, the player and it: three processes)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import shipped_model

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample" / "panoptic_demo"
BAG_STAMPS = {1_700_000_000_000_000_000 + k * 200_000_000 for k in range(6)}

SUBSCRIBER = r"""
import json, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import PoseArray
from light3dpose_msgs.msg import Skeleton3DArray
from light3dpose_ros.msgs.stamps import stamp_to_ns
last, timeout = int(sys.argv[1]), float(sys.argv[2])   # the bag's last set stamp
rclpy.init()
node = rclpy.create_node("downstream")
got, poses, types = [], [], {}
qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
node.create_subscription(Skeleton3DArray, "/light3dpose/skeletons", got.append, qos)
node.create_subscription(PoseArray, "/light3dpose/poses", poses.append, qos)
print("ready", flush=True)
end = time.monotonic() + timeout
while time.monotonic() < end and not any(stamp_to_ns(m.header.stamp) == last for m in got):
    rclpy.spin_once(node, timeout_sec=0.1)
    types.update(dict(node.get_topic_names_and_types()))
end = time.monotonic() + 2.0                 # the poses of the last set, published just after
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
for m in got:
    print(json.dumps({"stamp": stamp_to_ns(m.header.stamp), "frame": m.header.frame_id,
                      "num_cameras": m.num_cameras,
                      "people": [{"id": s.id, "layout": s.layout, "scores": list(s.joint_scores),
                                  "sources": list(s.joint_sources), "joints": len(s.joints),
                                  "x": [p.x for p in s.joints]}
                                 for s in m.skeletons]}))
print(json.dumps({"types": types.get("/light3dpose/skeletons"),
                  "pose_stamps": [stamp_to_ns(p.header.stamp) for p in poses]}))
node.destroy_node()
rclpy.try_shutdown()
"""


def static_bag(dst: Path, sets: int = 5) -> Path:
    """The sample's first set recorded `sets` times, 200 ms apart: the same 3 people standing
    still (the sample's own sets are unrelated frames, replayed with --no-track)."""
    from light3dpose_ros.bags.msgtypes import deserialize, serialize, time_msg
    from light3dpose_ros.bags.reader import BagReader, RawMessage
    from light3dpose_ros.bags.writer import BagWriter

    with BagReader(SAMPLE) as reader:
        first: dict[str, RawMessage] = {}
        for raw in reader.messages(list(reader.topics)):
            first.setdefault(raw.topic, raw)
        with BagWriter(dst) as writer:
            for topic, msgtype in reader.topics.items():
                writer.add_topic(topic, msgtype)
            for k in range(sets):
                for topic, raw in first.items():
                    msg = deserialize(raw.data, reader.topics[topic])
                    t = raw.log_time_ns + k * 200_000_000
                    msg.header.stamp = time_msg(t)
                    writer.write(topic, t, serialize(msg, reader.topics[topic]))
    return dst


def _env(domain: int) -> dict[str, str]:
    return dict(
        os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1"
    )


def test_skeletons_keep_their_ids_over_consecutive_sets_of_a_played_bag(tmp_path, ros_domain):
    pytest.importorskip("light3dpose_msgs.msg", reason="light3dpose_msgs not built (make msgs)")
    if shipped_model() is None:
        pytest.skip("needs the shipped model (3 people per set)")
    env = _env(ros_domain)
    bag = static_bag(tmp_path / "still.mcap", sets=6)
    script = tmp_path / "downstream.py"
    script.write_text(SUBSCRIBER)
    sub = subprocess.Popen(
        [sys.executable, str(script), str(max(BAG_STAMPS)), "240"],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert sub.stdout is not None and sub.stdout.readline().strip() == "ready"
    node = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "light3dpose_ros.cli",
            "node",
            "--calibration",
            str(REPO / "sample" / "panoptic_demo.yaml"),
            "--ros-args",
            "-p",
            "compressed:=true",
        ],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        # a twentieth of the recorded speed (a set every 4 s): the busy CPU node answers each set
        play = subprocess.run(
            [
                sys.executable,
                "-m",
                "light3dpose_ros.cli",
                "play",
                str(bag),
                "--rate",
                "0.05",
                "--wait-for-subscribers",
                "180",
            ],
            cwd=REPO,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        sub_out, _ = sub.communicate(timeout=260)
    finally:
        sub.kill() if sub.poll() is None else None
        node.send_signal(signal.SIGTERM)
        node_out, _ = node.communicate(timeout=60)
    assert play.returncode == 0, play.stdout + play.stderr
    assert node.returncode == 0, node_out
    lines = [json.loads(x) for x in sub_out.splitlines() if x.startswith("{")]
    sets, graph = lines[:-1], lines[-1]
    assert graph["types"] == ["light3dpose_msgs/msg/Skeleton3DArray"], node_out
    assert (
        {s["stamp"] for s in sets} <= BAG_STAMPS
        and sorted(s["stamp"] for s in sets) == [s["stamp"] for s in sets]
        and sets[-1]["stamp"] == max(BAG_STAMPS)
    )
    assert {s["stamp"] for s in sets} <= set(graph["pose_stamps"])  # the same sets as poses
    with_people = [s for s in sets if s["people"]]
    assert len(with_people) >= 3, (sets, node_out)  # first set: tracks are born
    ids = [sorted(p["id"] for p in s["people"]) for s in with_people]
    assert len(ids[0]) == 3 and all(i == ids[0] for i in ids), ids  # the same 3 ids every set
    assert min(ids[0]) >= 0
    for s in with_people:
        assert s["frame"] == "world" and s["num_cameras"] == 5
        for p in s["people"]:
            assert p["layout"] == "cmu14" and p["joints"] == len(p["scores"]) == 14
            assert sum(x > 0 for x in p["scores"]) >= 8 and max(p["scores"]) <= 1.5
            assert all((x > 0) == (src > 0) for x, src in zip(p["scores"], p["sources"]))

    # `replay` of the same bag writes the same messages (type, ids, sources, joints) to its MCAP
    from light3dpose_ros.bags.msgtypes import SKELETON_ARRAY, deserialize
    from light3dpose_ros.bags.reader import BagReader
    from light3dpose_ros.msgs.stamps import stamp_to_ns

    out = tmp_path / "replayed.mcap"
    rep = subprocess.run(
        [
            sys.executable,
            "-m",
            "light3dpose_ros.cli",
            "replay",
            str(bag),
            "-o",
            str(out),
            "--calibration",
            str(REPO / "sample" / "panoptic_demo.yaml"),
            "--no-progress",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert rep.returncode == 0, rep.stdout + rep.stderr
    with BagReader(out) as reader:
        assert reader.topics["/light3dpose/skeletons"] == SKELETON_ARRAY
        replayed = {}
        for raw in reader.messages(["/light3dpose/skeletons"]):
            msg = deserialize(raw.data, SKELETON_ARRAY)
            replayed[stamp_to_ns(msg.header.stamp)] = msg
    for s in with_people:  # (a busy node may drop a set: its tracks are then born later)
        msg = replayed[s["stamp"]]
        assert msg.num_cameras == s["num_cameras"] and msg.header.frame_id == s["frame"]
        assert sorted(p.id for p in msg.skeletons) == sorted(p["id"] for p in s["people"])
        for live in s["people"]:
            got = next(p for p in msg.skeletons if p.id == live["id"])
            assert list(got.joint_sources) == live["sources"]
            assert np.allclose([p.x for p in got.joints], live["x"], atol=1e-4, equal_nan=True)


def test_without_the_message_package_the_topic_is_off_and_says_why_once(monkeypatch, capfd, ros_domain):
    """light3dpose_msgs not importable (None in sys.modules makes `import` fail as for a missing
    package): no publisher, one warning naming the topic, the reason and the fix."""
    import rclpy
    from rclpy.qos import QoSProfile

    from light3dpose_ros.ros.messages import rclpy_factory
    from light3dpose_ros.ros.skeleton_topic import SkeletonTopic

    monkeypatch.setitem(sys.modules, "light3dpose_msgs.msg", None)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    node = rclpy.create_node("no_msgs", context=context)
    try:
        topic = SkeletonTopic(node, QoSProfile(depth=1), rclpy_factory(), "world")
        topic.publish([], 5, 3)  # a no-op, never an error
        assert topic.publisher is None and topic.topic_name == "~/skeletons (off)"
        assert "/no_msgs/skeletons" not in dict(node.get_topic_names_and_types())
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    err = capfd.readouterr().err
    assert err.count("~/skeletons (light3dpose_msgs/msg/Skeleton3DArray) is off") == 1, err
    assert "light3dpose_msgs" in err and "make msgs" in err
