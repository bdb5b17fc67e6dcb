"""The result topics replay writes: MarkerArray, PoseArray, Skeleton3DArray (+ the rig's TF).

MarkerArray and PoseArray come from the node's own builders (`ros/markers.py`, rclpy messages
serialized to CDR), so a replayed bag shows exactly what the live node publishes.
Skeleton3DArray is built with rosbags from msg_defs/ (no interface package needed).
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from ..geometry import Camera
from ..skeleton import Skeleton3D
from .types import SKELETON, SKELETON_ARRAY, header, typestore
from .writer import BagWriter

MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"


def skeleton_array_msg(skeletons: Sequence[Skeleton3D], stamp_ns: int, frame_id: str) -> Any:
    """light3dpose_msgs/Skeleton3DArray (rosbags type); missing joints stay NaN, score 0."""
    t = typestore().types
    point = t["geometry_msgs/msg/Point"]
    people = [t[SKELETON](id=int(s.id), score=float(s.score), layout=str(s.layout),
                          joints=[point(x=float(x), y=float(y), z=float(z)) for x, y, z in s.joints],
                          joint_scores=np.asarray(s.joint_scores, dtype=np.float32))
              for s in skeletons]
    return t[SKELETON_ARRAY](header=header(stamp_ns, frame_id), skeletons=people)


def skeletons_from_msg(msg: Any) -> list[Skeleton3D]:
    """Skeleton3DArray (any object with its fields) -> Skeleton3D list."""
    return [Skeleton3D(np.array([[p.x, p.y, p.z] for p in s.joints], dtype=np.float64),
                       np.asarray(s.joint_scores, dtype=np.float64), float(s.score), int(s.id),
                       str(s.layout)) for s in msg.skeletons]


class ResultTopics:
    """Declares and writes the result topics under `prefix`."""

    def __init__(self, prefix: str = "/light3dpose", frame_id: str = "world") -> None:
        prefix = "/" + prefix.strip("/")
        self.frame_id = frame_id
        self.markers = f"{prefix}/markers"
        self.poses = f"{prefix}/poses"
        self.skeletons = f"{prefix}/skeletons"
        self._previous = 0   # people in the previous set (markers DELETEALL bookkeeping)
        self._state: Any = None

    def declare(self, writer: BagWriter) -> None:
        writer.add_topic(self.markers, MARKER_ARRAY)
        writer.add_topic(self.poses, POSE_ARRAY)
        writer.add_topic(self.skeletons, SKELETON_ARRAY)

    def write(self, writer: BagWriter, stamp_ns: int, skeletons: Sequence[Skeleton3D]) -> None:
        from rclpy.serialization import serialize_message

        from ..ros import markers

        marker_msg, self._state = markers.marker_array(skeletons, stamp_ns, self.frame_id,
                                                       self._state)
        writer.write(self.markers, stamp_ns, serialize_message(marker_msg))
        writer.write(self.poses, stamp_ns,
                     serialize_message(markers.pose_array(skeletons, stamp_ns, self.frame_id)))
        writer.write_msg(self.skeletons, stamp_ns,
                         skeleton_array_msg(skeletons, stamp_ns, self.frame_id))

    def write_camera_tf(self, writer: BagWriter, cameras: Mapping[str, Camera],
                        frame_ids: Mapping[str, str], stamp_ns: int) -> None:
        """/tf_static: world -> each camera's optical frame (from the calibration)."""
        from scipy.spatial.transform import Rotation

        t = typestore().types
        transforms = []
        for name, cam in cameras.items():
            qx, qy, qz, qw = Rotation.from_matrix(cam.R.T).as_quat()
            cx, cy, cz = cam.center
            transforms.append(t["geometry_msgs/msg/TransformStamped"](
                header=header(stamp_ns, self.frame_id), child_frame_id=frame_ids.get(name, name),
                transform=t["geometry_msgs/msg/Transform"](
                    translation=t["geometry_msgs/msg/Vector3"](x=float(cx), y=float(cy),
                                                               z=float(cz)),
                    rotation=t["geometry_msgs/msg/Quaternion"](x=float(qx), y=float(qy),
                                                               z=float(qz), w=float(qw)))))
        writer.add_topic("/tf_static", TF_MESSAGE)
        writer.write_msg("/tf_static", stamp_ns, t[TF_MESSAGE](transforms=transforms))
