"""ROS messages -> `ViewMaps`: the fusion node's input (ros/mapmsg.py builds the view node's
output).

Two messages per view and frame, with the same header (stamp of the source image, its frame id),
like a camera's image + camera_info pair:
- the maps: sensor_msgs/CompressedImage (PNG of the 8/16-bit mosaic, `mapcodec`), format
  "mono8; png compressed mono8" / "mono16; png compressed mono16" as image_transport writes it,
  or sensor_msgs/Image "mono8"/"mono16" (raw mosaic, height 40 h);
- the metadata: sensor_msgs/CameraInfo: width, height, k, d, distortion_model = the camera's
  intrinsics the view node used; r and p carry the map affine and the quantization
  (`MapMeta.to_fields`, documented in docs/split.md); binning and roi stay 0.
Only pip-wheel message types are used: custom .msg types cannot be generated at runtime. The
reader takes any object with the messages' fields (rclpy or rosbags).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..geometry import Camera
from ..mapcodec import NUM_CHANNELS, MapCodecError, MapMeta, decode
from ..types import ViewMaps
from .sensor import ConvertError, camera_from_info
from .stamps import stamp_to_ns

PNG_FORMATS = {8: "mono8; png compressed mono8", 16: "mono16; png compressed mono16"}
RAW_ENCODINGS = {8: "mono8", 16: "mono16"}


def _raw_payload(msg: Any, meta: MapMeta) -> np.ndarray:
    """An Image's mosaic bytes without row padding, checked against the metadata."""
    want = RAW_ENCODINGS[meta.storage_bits]
    if str(msg.encoding) != want:
        raise ConvertError(
            "encoding",
            f"maps Image encoding {msg.encoding!r}, expected {want!r} "
            f"(the maps_info quantization needs {meta.storage_bits} bit)",
        )
    rows, row = NUM_CHANNELS * meta.height, meta.width * meta.storage_bits // 8
    if (int(msg.height), int(msg.width)) != (rows, meta.width):
        raise ConvertError(
            "size",
            f"maps Image {msg.width}x{msg.height}, expected "
            f"{meta.width}x{rows} ({NUM_CHANNELS} channels of "
            f"{meta.width}x{meta.height})",
        )
    step = int(msg.step)
    data = np.frombuffer(memoryview(msg.data).cast("B"), dtype=np.uint8)
    if step < row or data.size < step * (rows - 1) + row:
        raise ConvertError(
            "step", f"maps Image: step {step} and {data.size} bytes do not hold {rows} rows of {row} bytes"
        )
    if step == row:
        return data[: rows * row]
    return np.ascontiguousarray(np.lib.stride_tricks.as_strided(data, shape=(rows, row), strides=(step, 1)))


def msgs_to_view_maps(maps_msg: Any, info_msg: Any, extrinsic: Camera) -> ViewMaps:
    """(maps message, CameraInfo) + the calibration file's camera (for R, t) -> ViewMaps.

    Raises ConvertError with the reason (metadata, payload, intrinsics) for a throttled warning;
    its kind is "maps" for codec metadata and payload errors.
    """
    try:
        meta = MapMeta.from_fields(info_msg.r, info_msg.p, where="maps CameraInfo")
        camera = camera_from_info(info_msg, extrinsic)
        stamp = stamp_to_ns(maps_msg.header.stamp)
        if hasattr(maps_msg, "format"):
            fmt = str(maps_msg.format)
            if "png" not in fmt.lower():
                raise ConvertError(
                    "compressed",
                    f"maps CompressedImage format {fmt!r}, expected {PNG_FORMATS[meta.storage_bits]!r}",
                )
            return decode(memoryview(maps_msg.data).cast("B"), "png", meta, camera, stamp)
        return decode(
            _raw_payload(maps_msg, meta), "raw", meta, camera, stamp, big_endian=bool(maps_msg.is_bigendian)
        )
    except MapCodecError as exc:
        raise ConvertError("maps", str(exc)) from exc
