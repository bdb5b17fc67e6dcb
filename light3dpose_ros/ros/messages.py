"""rclpy messages: the factory of the msgs/ builders, Image / CompressedImage / CameraInfo built
from numpy images and cameras (the readers are in msgs/sensor.py)."""
from __future__ import annotations

import array
import importlib
from typing import Any

import cv2
import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from ..geometry import Camera
from ..msgs.factory import Make
from ..msgs.sensor import ENCODINGS, ConvertError
from ..msgs.stamps import ns_to_stamp


def rclpy_factory() -> Make:
    """Messages of the installed ROS 2 Python packages (numpy arrays become lists)."""
    cache: dict[str, Any] = {}

    def make(msgtype: str, **fields: Any) -> Any:
        cls = cache.get(msgtype)
        if cls is None:
            pkg, _, name = msgtype.split("/")
            cls = cache[msgtype] = getattr(importlib.import_module(f"{pkg}.msg"), name)
        return cls(**{k: v.tolist() if isinstance(v, np.ndarray) else v
                      for k, v in fields.items()})
    return make


def bgr_to_image(img: np.ndarray, stamp_ns: int, frame_id: str, encoding: str = "bgr8") -> Any:
    """BGR uint8 (H, W, 3) -> rclpy sensor_msgs/Image of `encoding` (bgr8, rgb8, mono8, ...)."""
    if encoding not in ENCODINGS:
        raise ConvertError("encoding", f"unsupported encoding {encoding!r} for a message we "
                           f"publish (supported: {', '.join(sorted(ENCODINGS))})")
    channels, code = ENCODINGS[encoding]
    inverse = {None: None, cv2.COLOR_RGB2BGR: cv2.COLOR_BGR2RGB,
               cv2.COLOR_GRAY2BGR: cv2.COLOR_BGR2GRAY, cv2.COLOR_BGRA2BGR: cv2.COLOR_BGR2BGRA,
               cv2.COLOR_RGBA2BGR: cv2.COLOR_BGR2RGBA}[code]
    out = img if inverse is None else cv2.cvtColor(img, inverse)
    out = np.ascontiguousarray(out)
    msg = Image()
    msg.header.stamp = ns_to_stamp(stamp_ns, Time)
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(out.shape[0]), int(out.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(out.shape[1] * channels)
    set_bytes(msg, out.tobytes())
    return msg


def bgr_to_compressed(img: np.ndarray, stamp_ns: int, frame_id: str, fmt: str = "jpeg",
                      quality: int = 90) -> Any:
    """BGR uint8 -> rclpy sensor_msgs/CompressedImage (jpeg or png)."""
    ext = {"jpeg": ".jpg", "jpg": ".jpg", "png": ".png"}.get(fmt)
    if ext is None:
        raise ConvertError("compressed", f"unsupported compressed format {fmt!r} (supported: jpeg, png)")
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if ext == ".jpg" else []
    ok, buf = cv2.imencode(ext, img, params)
    if not ok:
        raise ConvertError("compressed", f"OpenCV could not encode a {img.shape} image as {fmt}")
    msg = CompressedImage()
    msg.header.stamp = ns_to_stamp(stamp_ns, Time)
    msg.header.frame_id = frame_id
    msg.format = "jpeg" if ext == ".jpg" else "png"
    set_bytes(msg, buf.tobytes())
    return msg


def set_bytes(msg: Any, data: bytes) -> None:
    # array.array('B', bytes) is one memcpy; a list would be checked element by element
    msg.data = array.array("B", data)


def camera_to_info(camera: Camera, stamp_ns: int, frame_id: str) -> Any:
    """A Camera's intrinsics as rclpy sensor_msgs/CameraInfo (plumb_bob, P = K [I | 0])."""
    msg = CameraInfo()
    msg.header.stamp = ns_to_stamp(stamp_ns, Time)
    msg.header.frame_id = frame_id
    msg.width, msg.height = camera.width, camera.height
    msg.distortion_model = "plumb_bob"
    msg.d = [float(x) for x in camera.dist]
    msg.k = [float(x) for x in camera.K.ravel()]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    P = np.zeros((3, 4))
    P[:, :3] = camera.K
    msg.p = [float(x) for x in P.ravel()]
    return msg
