"""The result topics replay writes: MarkerArray, PoseArray, Skeleton3DArray (+ the rig's TF).

All three come from the node's own builders (`msgs/results.py`) over a rosbags factory, so a
replayed bag holds exactly what the live node publishes, byte for byte, and Skeleton3DArray
needs no built interface package here (its type is registered from the msg_defs/ text, the
same definitions the light3dpose_msgs package is built from).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from ..geometry import Camera
from ..msgs.factory import rosbags_factory
from ..msgs.names import NODE_NAME, WORLD_FRAME
from ..msgs.results import SkeletonMarkers, pose_array, skeleton_array
from ..types import Skeleton3D
from .msgtypes import MSG_PACKAGE, SKELETON_ARRAY, header, typestore
from .writer import BagWriter

MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"


class ResultTopics:
    """Declares and writes the result topics under `prefix`."""

    def __init__(self, prefix: str = f"/{NODE_NAME}", frame_id: str = WORLD_FRAME) -> None:
        prefix = "/" + prefix.strip("/")
        self.frame_id = frame_id
        self.markers = f"{prefix}/markers"
        self.poses = f"{prefix}/poses"
        self.skeletons = f"{prefix}/skeletons"
        self.make = rosbags_factory(typestore())
        self._markers = SkeletonMarkers(self.make, frame_id)  # keeps DELETEALL bookkeeping

    def declare(self, writer: BagWriter) -> None:
        writer.add_topic(self.markers, MARKER_ARRAY)
        writer.add_topic(self.poses, POSE_ARRAY)
        writer.add_topic(self.skeletons, SKELETON_ARRAY)

    def write(
        self, writer: BagWriter, stamp_ns: int, skeletons: Sequence[Skeleton3D], num_cameras: int = 0
    ) -> None:
        writer.write_msg(self.markers, stamp_ns, self._markers.build(skeletons, stamp_ns))
        writer.write_msg(self.poses, stamp_ns, pose_array(self.make, skeletons, stamp_ns, self.frame_id))
        writer.write_msg(
            self.skeletons,
            stamp_ns,
            skeleton_array(self.make, skeletons, stamp_ns, self.frame_id, MSG_PACKAGE, num_cameras),
        )

    def write_camera_tf(
        self, writer: BagWriter, cameras: Mapping[str, Camera], frame_ids: Mapping[str, str], stamp_ns: int
    ) -> None:
        """/tf_static: world -> each camera's optical frame (from the calibration)."""
        from scipy.spatial.transform import Rotation

        t = typestore().types
        transforms = []
        for name, cam in cameras.items():
            qx, qy, qz, qw = Rotation.from_matrix(cam.R.T).as_quat()
            cx, cy, cz = cam.center
            transforms.append(
                t["geometry_msgs/msg/TransformStamped"](
                    header=header(stamp_ns, self.frame_id),
                    child_frame_id=frame_ids.get(name, name),
                    transform=t["geometry_msgs/msg/Transform"](
                        translation=t["geometry_msgs/msg/Vector3"](x=float(cx), y=float(cy), z=float(cz)),
                        rotation=t["geometry_msgs/msg/Quaternion"](
                            x=float(qx), y=float(qy), z=float(qz), w=float(qw)
                        ),
                    ),
                )
            )
        writer.add_topic("/tf_static", TF_MESSAGE)
        writer.write_msg("/tf_static", stamp_ns, t[TF_MESSAGE](transforms=transforms))
