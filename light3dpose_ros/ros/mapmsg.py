"""`ViewMaps` -> rclpy messages: the view node's output (the message pair and its fields are
described in msgs/maps.py, which reads them back)."""

from __future__ import annotations

from typing import Any

from builtin_interfaces.msg import Time
from sensor_msgs.msg import CompressedImage, Image

from ..mapcodec import NUM_CHANNELS, MapCodec
from ..msgs.maps import PNG_FORMATS, RAW_ENCODINGS
from ..msgs.sensor import camera_to_info
from ..msgs.stamps import ns_to_stamp
from ..types import ViewMaps
from .messages import rclpy_factory, set_bytes

_MAKE = rclpy_factory()


def maps_message_type(compression: str) -> type:
    """The message class carrying the payload for a codec's compression."""
    return CompressedImage if compression == "png" else Image


def view_maps_to_msgs(maps: ViewMaps, codec: MapCodec, stamp_ns: int, frame_id: str) -> tuple[Any, Any, int]:
    """ViewMaps -> (maps message, CameraInfo, number of clipped values)."""
    data, meta, clipped = codec.encode(maps)
    info = camera_to_info(_MAKE, maps.camera, stamp_ns, frame_id)
    info.r, info.p = meta.to_fields()
    msg = maps_message_type(codec.compression)()
    msg.header.stamp = ns_to_stamp(stamp_ns, Time)
    msg.header.frame_id = frame_id
    if codec.compression == "png":
        msg.format = PNG_FORMATS[meta.storage_bits]
    else:
        msg.height, msg.width = NUM_CHANNELS * meta.height, meta.width
        msg.encoding = RAW_ENCODINGS[meta.storage_bits]
        msg.is_bigendian = 0
        msg.step = meta.width * meta.storage_bits // 8
    set_bytes(msg, data)
    return msg, info, clipped
