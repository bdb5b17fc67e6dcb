"""Map codec: quantization error bounds, exact zeros, payload round trips and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from light3dpose_ros.geometry import Camera, look_at
from light3dpose_ros.layout import CMU14_LIMBS, NUM_JOINTS, NUM_LIMBS
from light3dpose_ros.mapcodec import (
    NUM_CHANNELS,
    MapCodec,
    MapCodecError,
    MapMeta,
    decode,
    max_abs_error,
    mosaic_from_payload,
)
from light3dpose_ros.types import ViewMaps


def _camera() -> Camera:
    R, t = look_at([4.0, 0.0, 1.5], [0.0, 0.0, 1.0])
    K = np.array([[300.0, 0, 164], [0, 300.0, 92], [0, 0, 1]])
    return Camera("cam0", K, np.array([0.01, 0, 0, 0, 0]), R, t, 328, 184)


def _render(h: int = 23, w: int = 41, people: int = 2, seed: int = 0) -> ViewMaps:
    """Gaussian heatmaps and unit PAFs along random limbs: the shape of real 2D-stage output."""
    rng = np.random.default_rng(seed)
    heat = np.zeros((NUM_JOINTS, h, w), np.float32)
    pafs = np.zeros((NUM_LIMBS, 2, h, w), np.float32)
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float32)
    for _ in range(people):
        joints = rng.uniform([2, 2], [w - 3, h - 3], size=(NUM_JOINTS, 2)).astype(np.float32)
        for j, (x, y) in enumerate(joints):
            heat[j] = np.maximum(heat[j], np.exp(-((uu - x) ** 2 + (vv - y) ** 2) / 2.0))
        for k, (a, b) in enumerate(CMU14_LIMBS):
            d = joints[b] - joints[a]
            n = float(np.linalg.norm(d)) + 1e-6
            along = ((uu - joints[a][0]) * d[0] + (vv - joints[a][1]) * d[1]) / n
            across = np.abs((uu - joints[a][0]) * d[1] - (vv - joints[a][1]) * d[0]) / n
            on = (along >= 0) & (along <= n) & (across <= 1.0)
            pafs[k, 0][on] = d[0] / n
            pafs[k, 1][on] = d[1] / n
    heat += rng.normal(0, 0.003, heat.shape).astype(np.float32).clip(0, None)  # faint background
    A = np.array([[8.0, 0.0, 3.5], [0.0, 8.0, 3.5]])
    return ViewMaps(_camera(), heat.clip(0, 1), pafs, A, stamp_ns=123)


@pytest.mark.parametrize("bits", [8, 12, 16])
@pytest.mark.parametrize("compression", ["png", "raw"])
def test_round_trip_error_is_within_half_a_step(bits, compression):
    maps = _render()
    codec = MapCodec.uniform(bits, compression)
    data, meta, clipped = codec.encode(maps)
    assert clipped == 0
    back = decode(data, compression, meta, maps.camera, maps.stamp_ns)
    err_heat, err_paf = max_abs_error(maps, back)
    assert err_heat <= meta.heat.scale / 2 + 1e-7
    assert err_paf <= meta.paf.scale / 2 + 1e-7
    assert err_heat > 0  # quantization really happened (the renderer's values are not on steps)
    assert back.heatmaps.dtype == np.float32 and back.pafs.shape == maps.pafs.shape
    np.testing.assert_array_equal(back.map_to_image, maps.map_to_image)
    assert back.stamp_ns == 123 and back.camera is maps.camera
    # Zero stays exactly zero: PAFs are zero off the limbs.
    assert np.all(back.pafs[maps.pafs == 0] == 0)
    if compression == "raw":
        assert len(data) == NUM_CHANNELS * 23 * 41 * (1 if bits == 8 else 2)


def test_16_bit_is_much_finer_than_8_bit_and_png_is_lossless():
    maps = _render(seed=1)
    errors = {}
    for bits in (8, 16):
        payloads = {c: MapCodec.uniform(bits, c).encode(maps) for c in ("png", "raw")}
        (png, meta, _), (raw, _, _) = payloads["png"], payloads["raw"]
        np.testing.assert_array_equal(
            mosaic_from_payload(png, "png", meta), mosaic_from_payload(raw, "raw", meta)
        )
        assert len(png) < len(raw)  # sparse maps compress
        errors[bits] = max_abs_error(maps, decode(png, "png", meta, maps.camera))
    assert errors[16][0] < errors[8][0] / 100 and errors[16][1] < errors[8][1] / 100


def test_out_of_range_and_nan_values_are_clipped_and_counted():
    maps = _render()
    maps.heatmaps[0, 0, 0] = 1.5
    maps.heatmaps[1, 0, 0] = -0.2  # inside the default range: kept
    maps.heatmaps[2, 0, 0] = -0.4
    maps.pafs[0, 0, 0, 0] = np.nan
    codec = MapCodec.uniform(8)
    data, meta, clipped = codec.encode(maps)
    assert clipped == 3
    back = decode(data, "png", meta, maps.camera)
    assert back.heatmaps[0, 0, 0] == pytest.approx(1.25, abs=meta.heat.scale)
    assert back.heatmaps[1, 0, 0] == pytest.approx(-0.2, abs=meta.heat.scale)
    assert back.heatmaps[2, 0, 0] == pytest.approx(-0.25, abs=meta.heat.scale)
    assert back.pafs[0, 0, 0, 0] == 0.0


def test_custom_ranges_keep_negative_heat_values():
    maps = _render()
    maps.heatmaps[2, 1, 1] = -0.4
    assert MapCodec.uniform(16).encode(maps)[2] == 1
    codec = MapCodec(heat_bits=16, paf_bits=16, heat_range=(-0.5, 1.5))
    data, meta, clipped = codec.encode(maps)
    assert clipped == 0
    back = decode(data, "png", meta, maps.camera)
    assert back.heatmaps[2, 1, 1] == pytest.approx(-0.4, abs=meta.heat.scale)


def test_metadata_fields_round_trip_and_reject_bad_values():
    maps = _render()
    _, meta, _ = MapCodec.uniform(16).encode(maps)
    r, p = meta.to_fields()
    assert len(r) == 9 and len(p) == 12
    back = MapMeta.from_fields(r, p)
    assert (back.height, back.width, back.storage_bits) == (23, 41, 16)
    assert back.heat == meta.heat and back.paf == meta.paf
    np.testing.assert_array_equal(back.map_to_image, maps.map_to_image)

    def broken(index: int, value: float, field: str = "p") -> str:
        rr, pp = list(r), list(p)
        (pp if field == "p" else rr)[index] = value
        with pytest.raises(MapCodecError) as exc:
            MapMeta.from_fields(rr, pp, where="topic /cam0/maps_info")
        return str(exc.value)

    assert "codec version" in broken(8, 2.0, "r")
    assert "p[0] (heat bits)" in broken(0, 7.0)
    assert "p[7] (PAF bits)" in broken(7, 12.5)
    assert "(CMU14)" in broken(5, 17.0)
    assert "map h, w" in broken(6, 0.0, "r")
    assert "heat scale" in broken(1, -1.0)
    assert "non-finite" in broken(2, float("nan"), "r")
    assert "topic /cam0/maps_info" in broken(3, 0.0)
    with pytest.raises(MapCodecError, match="expected r of 9 and p of 12"):
        MapMeta.from_fields(r[:6], p)


def test_bad_payloads_are_rejected_with_the_reason():
    maps = _render()
    data, meta, _ = MapCodec.uniform(8, "raw").encode(maps)
    with pytest.raises(MapCodecError, match=r"bytes, expected 37720"):
        decode(data[:-1], "raw", meta, maps.camera)
    with pytest.raises(MapCodecError, match="not a decodable PNG"):
        decode(b"\x89PNG garbage", "png", meta, maps.camera)
    png, meta8, _ = MapCodec.uniform(8).encode(maps)
    _, meta16, _ = MapCodec.uniform(16).encode(maps)
    with pytest.raises(MapCodecError, match=r"expected .* uint16"):  # an 8-bit PNG, 16-bit meta
        decode(png, "png", meta16, maps.camera)
    other, _, _ = MapCodec.uniform(8).encode(_render(h=11, w=41))
    with pytest.raises(MapCodecError, match=r"expected \(920, 41\)"):
        decode(other, "png", meta8, maps.camera)
    with pytest.raises(MapCodecError, match="compression"):
        MapCodec(compression="jpeg")
    with pytest.raises(MapCodecError, match="bits"):
        MapCodec(paf_bits=17)


def test_raw_16_bit_big_endian_payload_decodes():
    maps = _render()
    data, meta, _ = MapCodec.uniform(16, "raw").encode(maps)
    swapped = np.frombuffer(data, "<u2").astype(">u2").tobytes()
    a = decode(data, "raw", meta, maps.camera)
    b = decode(swapped, "raw", meta, maps.camera, big_endian=True)
    np.testing.assert_array_equal(a.heatmaps, b.heatmaps)
    np.testing.assert_array_equal(a.pafs, b.pafs)


@pytest.mark.parametrize("bits,compression", [(8, "png"), (12, "png"), (8, "raw"), (12, "raw")])
def test_ros_messages_round_trip(bits, compression):  # uniform depths; the default mixes 12 + 8
    from sensor_msgs.msg import CameraInfo, CompressedImage, Image

    from light3dpose_ros.msgs.maps import msgs_to_view_maps
    from light3dpose_ros.ros.mapmsg import view_maps_to_msgs

    maps = _render()
    codec = MapCodec.uniform(bits, compression)
    msg, info, clipped = view_maps_to_msgs(maps, codec, 1_700_000_000_123_456_789, "cam0_optical")
    assert isinstance(msg, CompressedImage if compression == "png" else Image)
    assert isinstance(info, CameraInfo) and clipped == 0
    assert msg.header == info.header and info.header.frame_id == "cam0_optical"
    assert (info.width, info.height) == (328, 184)
    np.testing.assert_allclose(np.reshape(info.k, (3, 3)), maps.camera.K)
    # Through serialization, as DDS carries them.
    from rclpy.serialization import deserialize_message, serialize_message

    msg = deserialize_message(serialize_message(msg), type(msg))
    info = deserialize_message(serialize_message(info), CameraInfo)
    back = msgs_to_view_maps(msg, info, maps.camera)
    assert back.stamp_ns == 1_700_000_000_123_456_789
    _, meta, _ = codec.encode(maps)
    err_heat, err_paf = max_abs_error(maps, back)
    assert err_heat <= meta.heat.scale / 2 + 1e-7 and err_paf <= meta.paf.scale / 2 + 1e-7
    np.testing.assert_allclose(back.camera.K, maps.camera.K)
    np.testing.assert_array_equal(back.camera.R, maps.camera.R)


def test_ros_messages_padded_step_and_bad_fields_are_reported():
    from light3dpose_ros.msgs.maps import msgs_to_view_maps
    from light3dpose_ros.msgs.sensor import ConvertError
    from light3dpose_ros.ros.mapmsg import view_maps_to_msgs

    maps = _render()
    msg, info, _ = view_maps_to_msgs(maps, MapCodec.uniform(8, "raw"), 5, "c")
    rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.width)
    padded = np.zeros((msg.height, msg.width + 3), np.uint8)
    padded[:, : msg.width] = rows
    msg.step = msg.width + 3
    msg.data = padded.tobytes()
    back = msgs_to_view_maps(msg, info, maps.camera)
    assert max_abs_error(maps, back)[0] < 0.003  # half a step of the default heat range
    msg.encoding = "mono16"
    with pytest.raises(ConvertError, match="encoding 'mono16', expected 'mono8'"):
        msgs_to_view_maps(msg, info, maps.camera)
    msg.encoding = "mono8"
    info.r = [*list(info.r[:8]), 9.0]
    with pytest.raises(ConvertError, match="maps CameraInfo: codec version"):
        msgs_to_view_maps(msg, info, maps.camera)
    png, info, _ = view_maps_to_msgs(maps, MapCodec.uniform(8), 5, "c")
    png.format = "jpeg"
    with pytest.raises(ConvertError, match="format 'jpeg'"):
        msgs_to_view_maps(png, info, maps.camera)


def test_default_mixes_12_bit_heatmaps_with_8_bit_pafs_in_one_16_bit_mosaic():
    maps = _render(seed=2)
    codec = MapCodec()
    data, meta, _ = codec.encode(maps)
    assert (meta.heat.bits, meta.paf.bits, meta.storage_bits) == (12, 8, 16)
    back_meta = MapMeta.from_fields(*meta.to_fields())
    assert (back_meta.heat, back_meta.paf) == (meta.heat, meta.paf)
    back = decode(data, "png", back_meta, maps.camera)
    err_heat, err_paf = max_abs_error(maps, back)
    assert err_heat <= meta.heat.scale / 2 + 1e-7 < 0.0002
    assert err_paf <= meta.paf.scale / 2 + 1e-7 and err_paf > 0.001
    # The 8 bit PAF channels of the 16 bit mosaic hold no value above 255.
    from light3dpose_ros.mapcodec import mosaic_from_payload as unpack

    assert unpack(data, "png", meta)[NUM_JOINTS * 23 :].max() <= 255
