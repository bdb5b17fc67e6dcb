"""Image / CompressedImage / CameraInfo <-> numpy and cameras, by hand (no cv_bridge).

The readers take any object with the message's fields (rclpy messages, rosbags-deserialized
messages) and the builders a message factory (`ros.messages.rclpy_factory()` live,
`factory.rosbags_factory(typestore)` in bags), so live and offline code share them.
Every rejection is a `ConvertError` whose message is the reason (encoding, size, step, truncated
data, bad K ...), for the caller's throttled warning that names the topic.
"""

from __future__ import annotations

import array
from typing import Any

import cv2
import numpy as np

from ..geometry import Camera, CameraError, plumb_bob_intrinsics
from .factory import Make
from .stamps import header

# encoding -> (channels, the cv2 conversion to BGR or None); 8 bits per channel
ENCODINGS: dict[str, tuple[int, int | None]] = {
    "bgr8": (3, None),
    "8UC3": (3, None),
    "rgb8": (3, cv2.COLOR_RGB2BGR),
    "mono8": (1, cv2.COLOR_GRAY2BGR),
    "8UC1": (1, cv2.COLOR_GRAY2BGR),
    "bgra8": (4, cv2.COLOR_BGRA2BGR),
    "8UC4": (4, cv2.COLOR_BGRA2BGR),
    "rgba8": (4, cv2.COLOR_RGBA2BGR),
}
# What camera drivers publish besides (read only): usb_cam's and UVC drivers' YUV 4:2:2
# ("yuv422" is UYVY in sensor_msgs' image_encodings, "yuv422_yuy2" YUYV), industrial cameras'
# raw Bayer mosaics (OpenCV names a pattern by its second row: the codes cv_bridge uses) and 16-bit
# images (scaled to 8 bits as cv_bridge does, 255 / 65535; `is_bigendian` honoured).
READ_ENCODINGS: dict[str, tuple[int, int | None]] = {
    "yuv422": (2, cv2.COLOR_YUV2BGR_UYVY),
    "uyvy": (2, cv2.COLOR_YUV2BGR_UYVY),
    "yuv422_yuy2": (2, cv2.COLOR_YUV2BGR_YUY2),
    "yuyv": (2, cv2.COLOR_YUV2BGR_YUY2),
    "bayer_rggb8": (1, cv2.COLOR_BayerBG2BGR),
    "bayer_bggr8": (1, cv2.COLOR_BayerRG2BGR),
    "bayer_gbrg8": (1, cv2.COLOR_BayerGR2BGR),
    "bayer_grbg8": (1, cv2.COLOR_BayerGB2BGR),
}
SIXTEEN_BIT: dict[str, tuple[int, int | None]] = {
    "mono16": (1, cv2.COLOR_GRAY2BGR),
    "16UC1": (1, cv2.COLOR_GRAY2BGR),
    "bgr16": (3, None),
    "16UC3": (3, None),
    "rgb16": (3, cv2.COLOR_RGB2BGR),
    "bgra16": (4, cv2.COLOR_BGRA2BGR),
    "rgba16": (4, cv2.COLOR_RGBA2BGR),
}
SUPPORTED = sorted({**ENCODINGS, **READ_ENCODINGS, **SIXTEEN_BIT})
EVEN_WIDTH = ("yuv422", "uyvy", "yuv422_yuy2", "yuyv")  # two pixels share their chroma
COMPRESSED_FORMATS = ("jpeg", "jpg", "png")
MAX_SIDE = 16384  # pixels: larger claims are treated as corrupt headers


class ConvertError(ValueError):
    """A message that cannot be converted; the text is the reason, `kind` its category
    ("encoding", "size", "step", "truncated", "compressed", "camera_info"), for counters and
    warnings throttled per kind."""

    def __init__(self, kind: str, reason: str) -> None:
        super().__init__(reason)
        self.kind = kind


def _buffer(data: Any) -> np.ndarray:
    if isinstance(data, np.ndarray):
        return data.reshape(-1).view(np.uint8)
    return np.frombuffer(memoryview(data).cast("B"), dtype=np.uint8)


def image_to_bgr(msg: Any) -> np.ndarray:
    """sensor_msgs/Image -> BGR uint8 (H, W, 3), honouring `step` row padding and, for
    16-bit encodings, `is_bigendian`."""
    encoding = str(msg.encoding)
    table = {**ENCODINGS, **READ_ENCODINGS, **SIXTEEN_BIT}
    if encoding not in table:
        raise ConvertError(
            "encoding", f"unsupported encoding {encoding!r} (supported: {', '.join(SUPPORTED)})"
        )
    channels, code = table[encoding]
    depth = 2 if encoding in SIXTEEN_BIT else 1
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if not (0 < height <= MAX_SIDE and 0 < width <= MAX_SIDE):
        raise ConvertError("size", f"bad image size {width}x{height}")
    if encoding in EVEN_WIDTH and width % 2:
        raise ConvertError(
            "size",
            f"bad image size {width}x{height}: {encoding} needs an even "
            "width (two pixels share their chroma)",
        )
    if encoding.startswith("bayer_") and (width < 2 or height < 2):
        raise ConvertError(
            "size", f"bad image size {width}x{height}: a Bayer mosaic needs at least 2x2 pixels"
        )
    row = width * channels * depth
    if step < row:
        raise ConvertError("step", f"step {step} too small for {width} px of {encoding} ({row} bytes)")
    data = _buffer(msg.data)
    needed = step * (height - 1) + row
    if data.size < needed:
        raise ConvertError(
            "truncated",
            f"truncated data: {data.size} bytes, {width}x{height} {encoding} with step {step} needs {needed}",
        )
    rows = np.lib.stride_tricks.as_strided(data, shape=(height, row), strides=(step, 1))
    if depth == 2:
        order = ">" if int(getattr(msg, "is_bigendian", 0)) else "<"
        img16 = np.ascontiguousarray(rows).view(f"{order}u2").reshape(height, width, channels)
        img = cv2.convertScaleAbs(img16.astype(np.uint16), alpha=255.0 / 65535.0)
        img = img.reshape(height, width, channels)
    else:
        img = rows.reshape(height, width, channels)
    if code is None:
        return np.ascontiguousarray(img)
    return cv2.cvtColor(np.ascontiguousarray(img if channels > 1 else img[:, :, 0]), code)


def compressed_to_bgr(msg: Any) -> np.ndarray:
    """sensor_msgs/CompressedImage (JPEG or PNG) -> BGR uint8 (H, W, 3)."""
    fmt = str(msg.format).lower()
    if not any(f in fmt for f in COMPRESSED_FORMATS):
        raise ConvertError(
            "compressed", f"unsupported compressed format {msg.format!r} (supported: jpeg, png)"
        )
    data = _buffer(msg.data)
    if data.size == 0:
        raise ConvertError("compressed", "empty compressed image")
    img = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if img is None:
        raise ConvertError("compressed", f"cannot decode {data.size} bytes as {msg.format!r}")
    return img


def camera_info_intrinsics(msg: Any) -> tuple[np.ndarray, np.ndarray, int, int]:
    """sensor_msgs/CameraInfo -> (K (3, 3), dist (5,), width, height), validated."""
    width, height = int(msg.width), int(msg.height)
    if not (0 < width <= MAX_SIDE and 0 < height <= MAX_SIDE):
        raise ConvertError("camera_info", f"CameraInfo: bad image size {width}x{height}")
    try:
        K, dist = plumb_bob_intrinsics(msg.distortion_model, msg.d, msg.k)
    except CameraError as exc:
        raise ConvertError("camera_info", f"CameraInfo: {exc}") from exc
    return K, dist, width, height


def camera_from_info(msg: Any, extrinsic: Camera) -> Camera:
    """CameraInfo intrinsics with the calibration file's R, t (the camera's pose in the world)."""
    K, dist, width, height = camera_info_intrinsics(msg)
    try:
        return extrinsic.with_intrinsics(K, dist, width, height)
    except CameraError as exc:
        raise ConvertError("camera_info", f"CameraInfo: {exc}") from exc


def intrinsics_disagreement(
    file_cam: Camera, info_cam: Camera, rel_tol: float = 0.02, px_tol: float = 2.0
) -> str | None:
    """Why CameraInfo's intrinsics differ from the calibration file's, or None if they agree.

    fx, fy must agree within `rel_tol`, cx, cy within `px_tol` pixels and the distortion within
    0.05. A CameraInfo at another resolution agrees when it is a uniform rescale of the file's
    camera with K scaled to match (pixel centres at integers); a non-uniform one is reported.
    """
    reasons: list[str] = []
    Kf = file_cam.K.copy()
    if (file_cam.width, file_cam.height) != (info_cam.width, info_cam.height):
        sx, sy = info_cam.width / file_cam.width, info_cam.height / file_cam.height
        if abs(sx / sy - 1) > 0.01:
            reasons.append(
                f"image size {info_cam.width}x{info_cam.height} is not a uniform "
                f"rescale of the file's {file_cam.width}x{file_cam.height}"
            )
        Kf = file_cam.scaled(info_cam.width, info_cam.height).K
    Ki = info_cam.K
    for label, i, j in (("fx", 0, 0), ("fy", 1, 1)):
        if abs(Ki[i, j] - Kf[i, j]) > rel_tol * Kf[i, j]:
            reasons.append(f"{label} {Ki[i, j]:.1f} vs file {Kf[i, j]:.1f}")
    for label, i in (("cx", 0), ("cy", 1)):
        if abs(Ki[i, 2] - Kf[i, 2]) > px_tol:
            reasons.append(f"{label} {Ki[i, 2]:.1f} vs file {Kf[i, 2]:.1f}")
    if np.abs(info_cam.dist - file_cam.dist).max() > 0.05:
        reasons.append(
            f"distortion {np.round(info_cam.dist, 3).tolist()} vs file {np.round(file_cam.dist, 3).tolist()}"
        )
    return "; ".join(reasons) or None


# --- builders: numpy images and cameras -> messages of a factory (rclpy live, rosbags in bags) ---
def bgr_to_image(make: Make, img: np.ndarray, stamp_ns: int, frame_id: str, encoding: str = "bgr8") -> Any:
    """BGR uint8 (H, W, 3) -> sensor_msgs/Image of `encoding` (bgr8, rgb8, mono8, ...)."""
    if encoding not in ENCODINGS:
        raise ConvertError(
            "encoding",
            f"unsupported encoding {encoding!r} for a message we "
            f"publish (supported: {', '.join(sorted(ENCODINGS))})",
        )
    channels, code = ENCODINGS[encoding]
    inverse = {
        None: None,
        cv2.COLOR_RGB2BGR: cv2.COLOR_BGR2RGB,
        cv2.COLOR_GRAY2BGR: cv2.COLOR_BGR2GRAY,
        cv2.COLOR_BGRA2BGR: cv2.COLOR_BGR2BGRA,
        cv2.COLOR_RGBA2BGR: cv2.COLOR_BGR2RGBA,
    }[code]
    out = np.ascontiguousarray(img if inverse is None else cv2.cvtColor(img, inverse))
    return make(
        "sensor_msgs/msg/Image",
        header=header(make, stamp_ns, frame_id),
        height=int(out.shape[0]),
        width=int(out.shape[1]),
        encoding=encoding,
        is_bigendian=0,
        step=int(out.shape[1] * channels),
        data=_bytes(out.tobytes()),
    )


def bgr_to_compressed(
    make: Make, img: np.ndarray, stamp_ns: int, frame_id: str, fmt: str = "jpeg", quality: int = 90
) -> Any:
    """BGR uint8 -> sensor_msgs/CompressedImage (jpeg or png)."""
    ext = {"jpeg": ".jpg", "jpg": ".jpg", "png": ".png"}.get(fmt)
    if ext is None:
        raise ConvertError("compressed", f"unsupported compressed format {fmt!r} (supported: jpeg, png)")
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if ext == ".jpg" else []
    ok, buf = cv2.imencode(ext, img, params)
    if not ok:
        raise ConvertError("compressed", f"OpenCV could not encode a {img.shape} image as {fmt}")
    return make(
        "sensor_msgs/msg/CompressedImage",
        header=header(make, stamp_ns, frame_id),
        format="jpeg" if ext == ".jpg" else "png",
        data=_bytes(buf.tobytes()),
    )


def camera_to_info(make: Make, camera: Camera, stamp_ns: int, frame_id: str) -> Any:
    """A Camera's intrinsics as sensor_msgs/CameraInfo (plumb_bob, R = I, P = K [I | 0])."""
    P = np.hstack([camera.K, np.zeros((3, 1))])
    return make(
        "sensor_msgs/msg/CameraInfo",
        header=header(make, stamp_ns, frame_id),
        height=camera.height,
        width=camera.width,
        distortion_model="plumb_bob",
        d=np.asarray(camera.dist, dtype=np.float64),
        k=camera.K.ravel(),
        r=np.eye(3).ravel(),
        p=P.ravel(),
    )


def _bytes(data: bytes) -> array.array:
    # array.array('B', bytes) is one memcpy; rclpy checks a list element by element
    return array.array("B", data)
