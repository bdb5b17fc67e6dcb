"""`~/skeletons` (light3dpose_msgs/Skeleton3DArray): the typed result for downstream nodes.

Published where the light3dpose_msgs interface package (msg_defs/) is importable; otherwise the
topic is off and the node says so once, with the reason and the fix, and publishes everything
else as usual. The message comes from `msgs.results.skeleton_array`, the builder the bag tools use.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ..msgs.factory import Make
from ..msgs.results import skeleton_array
from ..types import Skeleton3D

TOPIC = "~/skeletons"
MSGTYPE = "light3dpose_msgs/msg/Skeleton3DArray"


def message_class() -> tuple[Any, str]:
    """(Skeleton3DArray class, "") or (None, why it cannot be imported)."""
    try:
        from light3dpose_msgs.msg import Skeleton3DArray
    except ImportError as exc:
        return None, f"the light3dpose_msgs package is not importable ({exc})"
    return Skeleton3DArray, ""


class SkeletonTopic:
    """The ~/skeletons publisher of `node` (None while the message package is missing)."""

    def __init__(self, node: Any, qos: Any, make: Make, frame_id: str) -> None:
        self.make, self.frame_id = make, frame_id
        cls, why = message_class()
        self.publisher = node.create_publisher(cls, TOPIC, qos) if cls is not None else None
        if self.publisher is None:
            node.get_logger().warning(
                f"{TOPIC} ({MSGTYPE}) is off: {why}; build msg_defs/ with `make msgs` (venv) or "
                "colcon (workspace, see the README). Markers and poses are published as usual."
            )

    @property
    def topic_name(self) -> str:
        return self.publisher.topic_name if self.publisher is not None else f"{TOPIC} (off)"

    def publish(self, people: Sequence[Skeleton3D], stamp_ns: int, num_cameras: int) -> None:
        if self.publisher is not None:
            self.publisher.publish(
                skeleton_array(self.make, people, stamp_ns, self.frame_id, num_cameras=num_cameras)
            )
