"""Image / CompressedImage / CameraInfo conversions by hand, on real Panoptic frames."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest
from conftest import DEMO as DATA
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from light3dpose_ros.msgs.sensor import (
    ENCODINGS,
    ConvertError,
    bgr_to_compressed,
    bgr_to_image,
    camera_from_info,
    camera_info_intrinsics,
    camera_to_info,
    compressed_to_bgr,
    image_to_bgr,
    intrinsics_disagreement,
)
from light3dpose_ros.msgs.stamps import ns_to_stamp, stamp_to_ns
from light3dpose_ros.ros.messages import rclpy_factory

MAKE = rclpy_factory()


@pytest.fixture(scope="module")
def frame() -> np.ndarray:
    img = cv2.imread(str(DATA / "00_03" / "00_03_00004500.jpg"))
    assert img is not None
    return cv2.resize(img, (96, 54), interpolation=cv2.INTER_AREA)


def padded(msg: Image, pad: int) -> Image:
    """The same image with `pad` junk bytes at the end of every row (step > width * channels)."""
    rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.step)
    junk = np.full((msg.height, pad), 7, np.uint8)
    out = Image(
        header=msg.header,
        height=msg.height,
        width=msg.width,
        encoding=msg.encoding,
        is_bigendian=0,
        step=msg.step + pad,
    )
    out.data = np.concatenate([rows, junk], axis=1).tobytes()
    return out


@pytest.mark.parametrize("encoding", ["bgr8", "rgb8", "bgra8", "rgba8", "8UC3"])
def test_colour_round_trip_with_row_padding(frame: np.ndarray, encoding: str) -> None:
    msg = bgr_to_image(MAKE, frame, 1_234_567_890_123, "cam", encoding)
    assert msg.step == 96 * ENCODINGS[encoding][0]
    assert np.array_equal(image_to_bgr(msg), frame)
    assert np.array_equal(image_to_bgr(padded(msg, 5)), frame)
    assert stamp_to_ns(msg.header.stamp) == 1_234_567_890_123


def test_rgb8_really_swaps_channels(frame: np.ndarray) -> None:
    msg = bgr_to_image(MAKE, frame, 0, "cam", "rgb8")
    raw = np.frombuffer(bytes(msg.data), np.uint8).reshape(54, 96, 3)
    assert np.array_equal(raw[..., ::-1], frame)
    msg.encoding = "bgr8"  # same bytes read as bgr8: channels come out swapped
    assert np.array_equal(image_to_bgr(msg), frame[..., ::-1])


def test_mono8(frame: np.ndarray) -> None:
    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    msg = padded(bgr_to_image(MAKE, frame, 0, "cam", "mono8"), 3)
    out = image_to_bgr(msg)
    assert out.shape == (54, 96, 3) and np.array_equal(out[..., 1], gray)


def test_compressed_jpeg_and_png(frame: np.ndarray) -> None:
    png = bgr_to_compressed(MAKE, frame, 5, "cam", "png")
    assert png.format == "png" and np.array_equal(compressed_to_bgr(png), frame)
    jpg = bgr_to_compressed(MAKE, frame, 5, "cam", "jpeg", quality=95)
    err = np.abs(compressed_to_bgr(jpg).astype(int) - frame).mean()
    assert jpg.format == "jpeg" and err < 6
    # a "format" string as image_transport writes it
    jpg.format = "bgr8; jpeg compressed bgr8"
    assert compressed_to_bgr(jpg).shape == frame.shape


@pytest.mark.parametrize(
    "mutate, kind, reason",
    [
        (lambda m: setattr(m, "encoding", "32FC1"), "encoding", "unsupported encoding '32FC1'"),
        (lambda m: setattr(m, "encoding", "bayer_rggb16"), "encoding", "unsupported encoding"),
        (lambda m: setattr(m, "step", 100), "step", "step 100 too small"),
        (lambda m: setattr(m, "width", 0), "size", "bad image size 0x54"),
        (lambda m: setattr(m, "height", 100000), "size", "bad image size"),
        (lambda m: setattr(m, "data", bytes(m.data)[:-1]), "truncated", "truncated data"),
    ],
)
def test_bad_images_are_rejected_with_the_reason(frame: np.ndarray, mutate, kind: str, reason: str) -> None:
    msg = bgr_to_image(MAKE, frame, 0, "cam", "bgr8")
    mutate(msg)
    with pytest.raises(ConvertError, match=reason) as err:
        image_to_bgr(msg)
    assert err.value.kind == kind


def test_bad_compressed_images_are_rejected() -> None:
    msg = CompressedImage(format="jpeg")
    with pytest.raises(ConvertError, match="empty"):
        compressed_to_bgr(msg)
    msg.data = b"\xff\xd8 not really a jpeg"
    with pytest.raises(ConvertError, match="cannot decode"):
        compressed_to_bgr(msg)
    msg.format = "tiff"
    with pytest.raises(ConvertError, match="unsupported compressed format"):
        compressed_to_bgr(msg)


def test_camera_info_round_trip_keeps_file_extrinsics(calib) -> None:
    cam = calib.cameras["00_03"]
    info = camera_to_info(MAKE, cam, 42, "00_03")
    assert isinstance(info, CameraInfo) and stamp_to_ns(info.header.stamp) == 42
    back = camera_from_info(info, cam)
    assert np.allclose(back.K, cam.K) and np.allclose(back.dist, cam.dist)
    assert np.array_equal(back.R, cam.R) and np.array_equal(back.t, cam.t)
    assert intrinsics_disagreement(cam, back) is None


def test_camera_info_disagreement_is_described(calib) -> None:
    cam = calib.cameras["00_03"]
    info = camera_to_info(MAKE, cam, 0, "00_03")
    info.k = [cam.K[0, 0] * 1.1, 0, cam.K[0, 2] + 10, 0, cam.K[1, 1], cam.K[1, 2], 0, 0, 1]
    why = intrinsics_disagreement(cam, camera_from_info(info, cam))
    assert why is not None and "fx" in why and "cx" in why and "fy" not in why
    # Half resolution with K scaled to match agrees; a squashed image or an unscaled K does not.
    half = cam.scaled(cam.width // 2, cam.height // 2)
    assert intrinsics_disagreement(cam, half) is None
    squashed = cam.with_intrinsics(half.K, cam.dist, cam.width // 2, cam.height)
    why = intrinsics_disagreement(cam, squashed)
    assert why is not None and "not a uniform rescale" in why
    unscaled = cam.with_intrinsics(cam.K, cam.dist, cam.width // 2, cam.height // 2)
    why = intrinsics_disagreement(cam, unscaled)
    assert why is not None and "fx" in why


@pytest.mark.parametrize(
    "mutate, reason",
    [
        (lambda m: m.k.__setitem__(0, float("nan")), "K must be 9 finite numbers"),
        (lambda m: setattr(m, "width", 0), "bad image size"),
        (lambda m: setattr(m, "distortion_model", "equidistant"), "not supported"),
        (lambda m: setattr(m, "d", [0.1, 0.0]), "expected 5"),
        (lambda m: m.k.__setitem__(0, -5.0), "fx, fy > 0"),
    ],
)
def test_bad_camera_info_is_rejected(calib, mutate, reason: str) -> None:
    cam = calib.cameras["00_06"]
    info = camera_to_info(MAKE, cam, 0, "00_06")
    mutate(info)
    with pytest.raises(ConvertError, match=reason) as err:
        camera_from_info(info, cam)
    assert err.value.kind == "camera_info"


def test_readers_take_rosbags_messages(frame: np.ndarray) -> None:
    """The bag tools deserialize with rosbags (numpy data): the same readers work on those."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    Img = store.types["sensor_msgs/msg/Image"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    live = bgr_to_image(MAKE, frame, 0, "cam", "rgb8")
    # rosbags builds its message classes at run time: the checker knows none of their fields
    msg: Any = Img(
        header=Header(stamp=Time(sec=1, nanosec=2), frame_id="cam"),
        height=54,
        width=96,
        encoding="rgb8",
        is_bigendian=0,
        step=live.step,
        data=np.frombuffer(bytes(live.data), np.uint8),
    )
    raw = store.serialize_cdr(msg, Img.__msgtype__)
    decoded: Any = store.deserialize_cdr(raw, Img.__msgtype__)
    assert np.array_equal(image_to_bgr(decoded), frame)
    assert stamp_to_ns(decoded.header.stamp) == 1_000_000_002
    assert ns_to_stamp(1_000_000_002, Time) == Time(sec=1, nanosec=2)
    Info = store.types["sensor_msgs/msg/CameraInfo"]
    info = Info(
        header=msg.header,
        height=54,
        width=96,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=np.array([50.0, 0, 48, 0, 50, 27, 0, 0, 1]),
        r=np.eye(3).ravel(),
        p=np.zeros(12),
        binning_x=0,
        binning_y=0,
        roi=store.types["sensor_msgs/msg/RegionOfInterest"](0, 0, 0, 0, False),
    )
    K, dist, width, height = camera_info_intrinsics(info)
    assert (width, height) == (96, 54) and K[0, 2] == 48 and dist.shape == (5,)


def _raw(data: np.ndarray, encoding: str, bigendian: int = 0, pad: int = 0) -> Image:
    """An Image of `data` (H, W[, C]) bytes as a driver publishes it, rows padded by `pad`."""
    h, w = data.shape[:2]
    rows = np.ascontiguousarray(data).view(np.uint8).reshape(h, -1)
    rows = np.concatenate([rows, np.full((h, pad), 7, np.uint8)], axis=1)
    msg = Image(height=h, width=w, encoding=encoding, is_bigendian=bigendian, step=rows.shape[1])
    msg.data = rows.tobytes()
    return msg


@pytest.mark.parametrize(
    "encoding, code", [("yuv422", cv2.COLOR_YUV2BGR_UYVY), ("yuv422_yuy2", cv2.COLOR_YUV2BGR_YUY2)]
)
def test_yuv422_as_usb_cam_publishes_it(encoding: str, code: int) -> None:
    """YUV 4:2:2 (usb_cam's and UVC drivers' default; sensor_msgs' "yuv422" is UYVY): the
    same pixels as cv2.cvtColor, and a grey picture (U = V = 128) comes out grey (so luma and
    chroma are not swapped)."""
    rng = np.random.default_rng(0)
    data = rng.integers(0, 256, (54, 96, 2), dtype=np.uint8)
    out = image_to_bgr(_raw(data, encoding, pad=4))
    assert np.array_equal(out, cv2.cvtColor(data, code))
    grey = np.empty((54, 96, 2), np.uint8)
    luma, chroma = (1, 0) if encoding == "yuv422" else (0, 1)  # UYVY: chroma first
    grey[..., luma], grey[..., chroma] = 90, 128
    out = image_to_bgr(_raw(grey, encoding)).astype(int)  # BT.601, luma 16..235
    assert np.abs(out - round((90 - 16) * 255 / 219)).max() <= 1
    with pytest.raises(ConvertError, match="even width"):
        image_to_bgr(_raw(data[:, :95], encoding))


# pattern -> (its first two rows' colours as BGR channel indices)
BAYER = {
    "bayer_rggb8": ((2, 1), (1, 0)),
    "bayer_bggr8": ((0, 1), (1, 2)),
    "bayer_gbrg8": ((1, 0), (2, 1)),
    "bayer_grbg8": ((1, 2), (0, 1)),
}


@pytest.mark.parametrize("encoding", sorted(BAYER))
def test_bayer_mosaics_of_industrial_cameras(frame: np.ndarray, encoding: str) -> None:
    """A mosaic made from a real frame with the pattern's own layout: the conversion equals
    cv2.cvtColor with cv_bridge's code, and a plain colour comes back as that colour (the
    pattern is not read as another one)."""
    codes = {
        "bayer_rggb8": cv2.COLOR_BayerBG2BGR,
        "bayer_bggr8": cv2.COLOR_BayerRG2BGR,
        "bayer_gbrg8": cv2.COLOR_BayerGR2BGR,
        "bayer_grbg8": cv2.COLOR_BayerGB2BGR,
    }

    def mosaic(bgr: np.ndarray) -> np.ndarray:
        out = np.empty(bgr.shape[:2], np.uint8)
        for dy, row in enumerate(BAYER[encoding]):
            for dx, channel in enumerate(row):
                out[dy::2, dx::2] = bgr[dy::2, dx::2, channel]
        return out

    raw = mosaic(frame)
    assert np.array_equal(image_to_bgr(_raw(raw, encoding, pad=3)), cv2.cvtColor(raw, codes[encoding]))
    plain = np.empty((20, 20, 3), np.uint8)
    plain[:] = (20, 120, 220)
    out = image_to_bgr(_raw(mosaic(plain), encoding))
    assert np.abs(out[2:-2, 2:-2].astype(int) - (20, 120, 220)).max() <= 2


@pytest.mark.parametrize("encoding", ["mono16", "16UC1"])
@pytest.mark.parametrize("bigendian", [0, 1])
def test_sixteen_bit_mono_both_byte_orders(encoding: str, bigendian: int) -> None:
    """16-bit images scaled to 8 bits as cv_bridge does (255 / 65535), in the byte order the
    message says: the same as OpenCV's conversion of the 16-bit values."""
    rng = np.random.default_rng(1)
    values = rng.integers(0, 65536, (54, 96), dtype=np.uint16)
    data = values.astype(">u2" if bigendian else "<u2")
    expected = cv2.cvtColor(cv2.convertScaleAbs(values, alpha=255.0 / 65535.0), cv2.COLOR_GRAY2BGR)
    assert np.array_equal(image_to_bgr(_raw(data, encoding, bigendian, pad=2)), expected)
    with pytest.raises(ConvertError, match="truncated"):
        msg = _raw(data, encoding, bigendian)
        msg.data = bytes(msg.data)[:-1]
        image_to_bgr(msg)


def test_depth_float_stays_refused() -> None:
    msg = _raw(np.zeros((4, 4), np.float32), "32FC1")
    with pytest.raises(ConvertError, match="unsupported encoding '32FC1'") as info:
        image_to_bgr(msg)
    assert info.value.kind == "encoding"


@pytest.mark.parametrize(
    "model, d, dist",
    [
        ("plumb_bob", [0.1, -0.05, 0.001, 0.002, 0.01], [0.1, -0.05, 0.001, 0.002, 0.01]),
        ("PLUMB_BOB", [0.1, -0.05, 0.001, 0.002], [0.1, -0.05, 0.001, 0.002, 0.0]),
        ("rational_polynomial", [0.1, 0.0, 0.0, 0.0, 0.02, 0, 0, 0], [0.1, 0.0, 0.0, 0.0, 0.02]),
        ("rational_polynomial", [0.1, 0.0, 0.0, 0.0, 0.02, 0.3, 0, 0], "k4..k6"),
        ("none", [], [0.0] * 5),
        ("none", [0.1, 0, 0, 0, 0], "with coefficients"),
        ("equidistant", [0.1, 0.0, 0.0, 0.0], "is not supported"),
        ("plumb_bob", [0.1, 0.0], "expected 5 plumb_bob coefficients"),
    ],
)
def test_one_distortion_rule_for_camera_info_and_calibration_files(tmp_path, model, d, dist):
    """geometry.plumb_bob_intrinsics decides for a live CameraInfo, a bag's and a ROS
    camera_calibration YAML alike: the same models and counts pass, the same are refused."""
    import yaml

    from light3dpose_ros.calib.camera_info import load_camera_info_yaml
    from light3dpose_ros.calib.rig import CalibrationError
    from light3dpose_ros.geometry import Camera, CameraError

    k = [600.0, 0, 320, 0, 600, 240, 0, 0, 1]
    info = CameraInfo(width=640, height=480, distortion_model=model, d=[float(x) for x in d], k=k)
    path = tmp_path / "cam.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "image_width": 640,
                "image_height": 480,
                "distortion_model": model,
                "camera_matrix": {"rows": 3, "cols": 3, "data": k},
                "distortion_coefficients": {"rows": 1, "cols": len(d), "data": d},
            }
        )
    )
    if isinstance(dist, str):
        for error, read in (
            (ConvertError, lambda: camera_info_intrinsics(info)),
            (CalibrationError, lambda: load_camera_info_yaml(path, "c")),
            (
                CameraError,
                lambda: Camera.from_camera_info(
                    "c", k=k, d=d, distortion_model=model, width=640, height=480, R=np.eye(3), t=np.zeros(3)
                ),
            ),
        ):
            with pytest.raises(error, match=dist):
                read()
        return
    np.testing.assert_array_equal(camera_info_intrinsics(info)[1], dist)
    np.testing.assert_array_equal(load_camera_info_yaml(path, "c")["dist"], dist)


def test_builders_give_the_same_bytes_live_and_in_bags(frame: np.ndarray, calib) -> None:
    """One builder for the live node (rclpy) and the bag tools (rosbags): the bag's bytes read
    back by rclpy are the live message (rclpy's own bytes differ only in alignment padding)."""
    from rclpy.serialization import deserialize_message

    from light3dpose_ros.bags.msgtypes import serialize, typestore
    from light3dpose_ros.msgs.factory import rosbags_factory

    bags = rosbags_factory(typestore())
    cam = calib.cameras["00_03"]
    for build, msgtype in (
        (lambda make: bgr_to_image(make, frame, 1_700_000_000_123, "c", "bgr8"), "sensor_msgs/msg/Image"),
        (lambda make: bgr_to_compressed(make, frame, 7, "c", "jpeg", 90), "sensor_msgs/msg/CompressedImage"),
        (lambda make: camera_to_info(make, cam, 7, "c"), "sensor_msgs/msg/CameraInfo"),
    ):
        live = build(MAKE)
        assert deserialize_message(serialize(build(bags), msgtype), type(live)) == live, msgtype
