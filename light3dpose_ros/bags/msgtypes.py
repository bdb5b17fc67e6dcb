"""One rosbags typestore for every bag tool: ROS 2 Jazzy types + our Skeleton3D messages."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ..config import share_file
from ..msgs.results import MSG_PACKAGE
from ..msgs.stamps import ns_to_stamp

SKELETON = f"{MSG_PACKAGE}/msg/Skeleton3D"
SKELETON_ARRAY = f"{MSG_PACKAGE}/msg/Skeleton3DArray"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)


@functools.lru_cache(maxsize=1)
def typestore() -> Typestore:
    """Jazzy message types plus msg_defs/Skeleton3D*.msg (registered from the .msg text)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for name in ("Skeleton3D", "Skeleton3DArray"):
        path = share_file(f"msg_defs/{name}.msg")
        types.update(get_types_from_msg(path.read_text(), f"{MSG_PACKAGE}/msg/{name}"))
    store.register(types)
    return store


def register_msgdef(msgtype: str, fmt: str, text: str) -> bool:
    """Register a type found in a bag (ros2msg text with its dependencies); False if unusable."""
    store = typestore()
    if msgtype in store.types:
        return True
    if fmt != "ros2msg" or not text:
        return False
    types: dict[str, Any] = {}
    try:
        name = msgtype
        for block in text.split("=" * 80 + "\n"):
            block = block.strip("\n")
            if block.startswith("MSG: "):
                header, _, block = block.partition("\n")
                dep = header[5:].strip()
                name = dep if "/msg/" in dep else dep.replace("/", "/msg/", 1)
            if name not in store.types:
                types.update(get_types_from_msg(block, name))
        store.register(types)
    except Exception:  # a definition rosbags cannot parse: the topic stays undecodable
        return False
    return msgtype in store.types


def msgdef(msgtype: str) -> str:
    """The ros2msg definition text (with dependencies) as MCAP schemas carry it."""
    return typestore().generate_msgdef(msgtype, ros_version=2)[0]


def serialize(msg: Any, msgtype: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, msgtype))


def deserialize(data: bytes | memoryview, msgtype: str) -> Any:
    return typestore().deserialize_cdr(data, msgtype)


def time_msg(ns: int) -> Any:
    """builtin_interfaces/Time (rosbags type) of integer nanoseconds."""
    return ns_to_stamp(ns, typestore().types["builtin_interfaces/msg/Time"])


def header(ns: int, frame_id: str) -> Any:
    return typestore().types["std_msgs/msg/Header"](stamp=time_msg(ns), frame_id=frame_id)


def u8(data: bytes | np.ndarray) -> np.ndarray:
    return np.frombuffer(bytes(data), dtype=np.uint8) if not isinstance(data, np.ndarray) else data
