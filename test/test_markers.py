"""Result messages: the same builders give rclpy and rosbags messages with identical CDR bytes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from visualization_msgs.msg import Marker, MarkerArray

from light3dpose_ros.layout import CMU14_LIMBS, person_color
from light3dpose_ros.msgs.factory import rosbags_factory
from light3dpose_ros.msgs.results import (
    DELETEALL,
    LINE_LIST,
    SPHERE_LIST,
    MarkerStyle,
    SkeletonMarkers,
    pose_array,
    skeleton_array,
    skeletons_from_array,
)
from light3dpose_ros.ros.messages import rclpy_factory
from light3dpose_ros.types import Skeleton3D

ROOT = Path(__file__).resolve().parents[1]


def person(offset: float, pid: int, missing: tuple[int, ...] = ()) -> Skeleton3D:
    joints = np.stack([np.full(14, offset), np.linspace(0, 0.5, 14), np.linspace(1.7, 0.1, 14)], 1)
    scores = np.linspace(0.9, 0.5, 14)
    joints[list(missing)] = np.nan
    scores[list(missing)] = 0
    return Skeleton3D(joints, scores, 0.8, pid)


@pytest.fixture(scope="module")
def store():
    st = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in ("Skeleton3D", "Skeleton3DArray"):
        text = (ROOT / "msg_defs" / f"{name}.msg").read_text()
        types.update(get_types_from_msg(text, f"light3dpose_msgs/msg/{name}"))
    st.register(types)
    return st


def test_marker_array_content() -> None:
    people = [person(0.0, 3), person(1.0, 7, missing=(4, 10))]
    arr = SkeletonMarkers(rclpy_factory(), "world").build(people, 1_500_000_123)
    assert isinstance(arr, MarkerArray)
    by_ns: dict[str, dict[int, Marker]] = {}
    for m in arr.markers:
        by_ns.setdefault(m.ns, {})[m.id] = m
        assert m.header.frame_id == "world"
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1, 500_000_123)
        assert m.pose.orientation.w == 1.0 and m.lifetime.nanosec == 500_000_000
    assert set(by_ns) == {"person_3", "person_7"}
    joints, limbs = by_ns["person_7"][0], by_ns["person_7"][1]
    assert joints.type == SPHERE_LIST and len(joints.points) == 12  # 2 missing joints
    dropped = sum(1 for a, b in CMU14_LIMBS if {a, b} & {4, 10})
    assert limbs.type == LINE_LIST and len(limbs.points) == 2 * (13 - dropped)
    assert (joints.color.r, joints.color.g, joints.color.b) == pytest.approx(person_color(7))
    assert by_ns["person_3"][2].text == "3"


def test_deleteall_when_people_vanish() -> None:
    builder = SkeletonMarkers(rclpy_factory(), "world", MarkerStyle(label_height=0))
    first = builder.build([person(0, 1), person(1, 2)], 0)
    assert all(m.action != DELETEALL for m in first.markers)
    second = builder.build([person(1, 2)], 1)
    assert second.markers[0].action == DELETEALL
    assert {m.ns for m in second.markers[1:]} == {"person_2"}
    third = builder.build([person(1, 2)], 2)
    assert all(m.action != DELETEALL for m in third.markers)
    assert [m.action for m in builder.build([], 3).markers] == [DELETEALL]
    assert builder.build([], 4).markers == []


def test_untracked_people_get_index_namespaces() -> None:
    arr = SkeletonMarkers(rclpy_factory(), "w").build([person(0, -1), person(1, -1)], 0)
    assert {m.ns for m in arr.markers} == {"person_0", "person_1"}


def test_pose_array_order_and_missing() -> None:
    people = [person(0.0, 1, missing=(2,)), person(1.0, 2)]
    make = rclpy_factory()
    skip = pose_array(make, people, 7, "world")
    assert len(skip.poses) == 27 and skip.header.frame_id == "world"
    assert skip.poses[2].position.z == pytest.approx(people[0].joints[3, 2])  # joint 2 skipped
    assert skip.poses[13].position.x == 1.0  # person 2 starts
    nan = pose_array(make, people, 7, "world", missing="nan")
    assert len(nan.poses) == 28 and np.isnan(nan.poses[2].position.x)
    assert nan.poses[14 + 5].position.y == pytest.approx(people[1].joints[5, 1])


def test_rclpy_and_rosbags_messages_are_the_same_message(store) -> None:
    """rosbags-built bytes, read by rclpy, equal the rclpy-built message field for field (and
    the other way round). Byte equality is not asked: rclpy leaves CDR padding uninitialized."""
    people = [person(0.0, 3), person(1.0, 7, missing=(4,))]
    live = SkeletonMarkers(rclpy_factory(), "world").build(people, 123)
    bag = SkeletonMarkers(rosbags_factory(store), "world").build(people, 123)
    mtype = "visualization_msgs/msg/MarkerArray"
    live_wire = deserialize_message(serialize_message(live), MarkerArray)  # float32 rounding
    assert deserialize_message(bytes(store.serialize_cdr(bag, mtype)), MarkerArray) == live_wire
    again = store.deserialize_cdr(serialize_message(live), mtype)
    assert len(again.markers) == len(bag.markers)
    assert again.markers[3].points[5].z == bag.markers[3].points[5].z
    live_p = pose_array(rclpy_factory(), people, 9, "world")
    bag_p = pose_array(rosbags_factory(store), people, 9, "world")
    assert deserialize_message(
        bytes(store.serialize_cdr(bag_p, "geometry_msgs/msg/PoseArray")), PoseArray
    ) == deserialize_message(serialize_message(live_p), PoseArray)


def test_skeleton_array_round_trip(store) -> None:
    people = [person(0.0, 3), person(1.0, 7, missing=(4, 9))]
    msg = skeleton_array(rosbags_factory(store), people, 55, "world")
    mtype = "light3dpose_msgs/msg/Skeleton3DArray"
    back = store.deserialize_cdr(store.serialize_cdr(msg, mtype), mtype)
    assert back.header.stamp.nanosec == 55 and back.header.frame_id == "world"
    got = skeletons_from_array(back)
    assert [s.id for s in got] == [3, 7] and got[1].layout == "cmu14"
    assert np.array_equal(got[1].valid, people[1].valid)
    assert np.allclose(got[1].joints[got[1].valid], people[1].joints[people[1].valid])
    assert got[1].joint_scores[4] == 0 and got[0].joint_scores[0] == pytest.approx(0.9)


def test_skeleton_array_sources_and_live_bytes_match_bags(store) -> None:
    """Joint sources from the decoder's / tracker's extra; the built light3dpose_msgs package
    (live) and the bag typestore carry the same message."""
    msgs = pytest.importorskip("light3dpose_msgs.msg", reason="light3dpose_msgs not built")
    vol = person(0.0, 3, missing=(2,))
    vol.extra = {"volume_joints": [5, 6, 2], "filled_joints": [13]}
    coasted = person(1.0, 7, missing=(4,))
    coasted.extra = {"coasted": True}
    people = [vol, coasted]
    bag = skeleton_array(rosbags_factory(store), people, 3_000_000_007, "world", num_cameras=4)
    live = skeleton_array(rclpy_factory(), people, 3_000_000_007, "world", num_cameras=4)
    assert isinstance(live, msgs.Skeleton3DArray) and live.num_cameras == 4
    S = msgs.Skeleton3D
    src = list(live.skeletons[0].joint_sources)
    assert src[2] == S.SOURCE_MISSING and src[5] == src[6] == S.SOURCE_VOLUME
    assert src[13] == S.SOURCE_TRACKER and src[0] == S.SOURCE_VIEWS
    assert not live.skeletons[0].coasted and live.skeletons[1].coasted
    assert (
        list(live.skeletons[1].joint_sources)
        == [S.SOURCE_TRACKER] * 4 + [S.SOURCE_MISSING] + [S.SOURCE_TRACKER] * 9
    )
    # the live CDR read with the bag typestore is the bag's message (padding bytes aside)
    mtype = "light3dpose_msgs/msg/Skeleton3DArray"
    back = store.deserialize_cdr(bytes(serialize_message(live)), mtype)
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id, back.num_cameras) == (
        3,
        7,
        "world",
        4,
    )
    for got, want in zip(back.skeletons, bag.skeletons, strict=True):
        assert (got.id, got.layout, got.coasted) == (want.id, want.layout, want.coasted)
        assert got.score == pytest.approx(want.score)
        assert np.array_equal(got.joint_sources, want.joint_sources)
        assert np.array_equal(got.joint_scores, want.joint_scores)
        got_xyz, want_xyz = (np.array([[p.x, p.y, p.z] for p in m.joints]) for m in (got, want))
        assert np.array_equal(got_xyz, want_xyz, equal_nan=True)
