"""Bags: make-bag from the real Panoptic demo folders, reading (.mcap dir, .db3 dir, single
.mcap), topic discovery, damaged files, the MCAP writer read back with the `mcap` library, and
the contact sheet. Images are downscaled (scale 0.2) and frames few, to stay quick."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from light3dpose_ros.bags.contact_sheet import contact_sheet, draw_skeletons
from light3dpose_ros.bags.make_bag import BagOptions, make_bag
from light3dpose_ros.bags.msgtypes import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, SKELETON_ARRAY, deserialize
from light3dpose_ros.bags.outputs import ResultTopics
from light3dpose_ros.bags.reader import BagError, BagReader
from light3dpose_ros.bags.topics import find_camera_topics
from light3dpose_ros.bags.writer import BagWriteError, BagWriter
from light3dpose_ros.calib.load import load_calibration
from light3dpose_ros.calib.rig import Calibration
from light3dpose_ros.geometry import look_at
from light3dpose_ros.layout import person_color
from light3dpose_ros.msgs.names import camera_namespace
from light3dpose_ros.msgs.results import skeletons_from_array
from light3dpose_ros.msgs.stamps import stamp_to_ns
from light3dpose_ros.types import Skeleton3D

CAMS = ["00_03", "00_06", "00_12"]


@pytest.fixture(scope="module")
def calib(demo_dir: Path) -> Calibration:
    return load_calibration(demo_dir / "camera_parameters.json")


def _make(demo_dir: Path, calib: Calibration, out: Path, **kw) -> tuple[Calibration, list[int]]:
    kw.setdefault("scale", 0.2)
    kw.setdefault("max_frames", 2)
    return make_bag(demo_dir, out, calib, CAMS, BagOptions(**kw))


@pytest.mark.parametrize("compressed", [True, False])
def test_make_bag_topics_are_the_ones_the_node_subscribes(tmp_path: Path, compressed: bool) -> None:
    """For awkward camera names, the node (calibration without topics) subscribes to what
    make-bag recorded: one namespace rule (msgs.names) on both sides."""
    from light3dpose_ros.calib.ours import save_calibration
    from light3dpose_ros.geometry import Camera
    from light3dpose_ros.ros.common import load_rig
    from light3dpose_ros.ros.params import InputSettings

    names = {"_a": "_a", "left-cam": "left_cam", "00_03": "cam_00_03", "b.c": "b_c"}
    cams = {}
    for i, name in enumerate(names):
        R, t = look_at([3.0 * np.cos(i), 3.0 * np.sin(i), 2.0], [0.0, 0.0, 1.0])
        cams[name] = Camera(
            name, np.array([[60.0, 0, 32], [0, 60, 24], [0, 0, 1]]), np.zeros(5), R, t, 64, 48
        )
        (tmp_path / "img" / name).mkdir(parents=True)
        cv2.imwrite(str(tmp_path / "img" / name / f"{name}_0001.png"), np.zeros((48, 64, 3), np.uint8))
    save_calibration(Calibration(cams), tmp_path / "rig.yaml")
    make_bag(
        tmp_path / "img",
        tmp_path / "bag.mcap",
        Calibration(cams),
        list(names),
        BagOptions(compressed=compressed),
    )
    rig = load_rig(InputSettings(calibration=str(tmp_path / "rig.yaml"), compressed=compressed), None)
    with BagReader(tmp_path / "bag.mcap") as reader:
        assert set(reader.topics) == {t for pair in rig.topics.values() for t in pair}
    assert {name: rig.topics[name][1] for name in names} == {
        name: f"/{ns}/camera_info" for name, ns in names.items()
    }


def test_make_bag_reads_back_with_stamps_frames_and_scaled_intrinsics(tmp_path, demo_dir, calib):
    out_calib, stamps = _make(demo_dir, calib, tmp_path / "bag", jitter_ms=8.0, max_frames=3)
    assert (tmp_path / "bag" / "metadata.yaml").is_file()
    assert len(stamps) == 3 and np.all(np.diff(stamps) == 200_000_000)  # 5 Hz
    with BagReader(tmp_path / "bag") as reader:
        assert not reader.recovered
        assert set(reader.topics) == {
            f"/{camera_namespace(c)}/{s}" for c in CAMS for s in ("image_raw/compressed", "camera_info")
        }
        assert all(n == 3 for n in reader.counts.values())
        msgs = list(reader.messages())
    assert reader.damage is None and len(msgs) == 3 * 2 * len(CAMS)
    assert [m.log_time_ns for m in msgs] == sorted(m.log_time_ns for m in msgs)
    offsets: dict[str, set[int]] = {}
    for m in msgs:
        cam = m.topic.split("/")[1][len("cam_") :]
        msg = deserialize(m.data, m.msgtype)
        assert msg.header.frame_id == camera_namespace(cam)
        assert stamp_to_ns(msg.header.stamp) == m.log_time_ns
        nominal = [s for s in stamps if abs(m.log_time_ns - s) < 50_000_000]
        assert len(nominal) == 1
        offsets.setdefault(cam, set()).add(m.log_time_ns - nominal[0])
        if m.msgtype == CAMERA_INFO:
            cam_scaled = out_calib.cameras[cam]
            assert (msg.width, msg.height) == (384, 216)
            np.testing.assert_allclose(np.asarray(msg.k).reshape(3, 3), cam_scaled.K)
            np.testing.assert_allclose(msg.d, calib.cameras[cam].dist)
        else:
            assert m.msgtype == COMPRESSED_IMAGE and msg.format == "jpeg"
            img = cv2.imdecode(np.asarray(msg.data), cv2.IMREAD_COLOR)
            assert img is not None and img.shape == (216, 384, 3)
    # one constant jitter per camera (within +-8 ms), not the same for all cameras
    assert all(len(v) == 1 for v in offsets.values())
    jitters = [next(iter(v)) for v in offsets.values()]
    assert max(abs(j) for j in jitters) <= 8_000_000 and len(set(jitters)) == len(CAMS)
    assert out_calib.image_topics["00_03"] == "/cam_00_03/image_raw/compressed"


def test_sqlite3_and_single_file_mcap_hold_the_same_messages(tmp_path, demo_dir, calib):
    _make(demo_dir, calib, tmp_path / "db", storage="sqlite3", compressed=False, max_frames=1)
    _make(demo_dir, calib, tmp_path / "one.mcap", compressed=False, max_frames=1)
    assert next((tmp_path / "db").glob("*.db3")).is_file()
    with BagReader(tmp_path / "db") as a, BagReader(tmp_path / "one.mcap") as b:
        ma, mb = list(a.messages()), list(b.messages())
        assert a.topics == b.topics
    assert len(ma) == len(mb) == 2 * len(CAMS)
    key = lambda m: (m.log_time_ns, m.topic)  # noqa: E731
    assert [(m.topic, m.log_time_ns, m.data) for m in sorted(ma, key=key)] == [
        (m.topic, m.log_time_ns, m.data) for m in sorted(mb, key=key)
    ]
    img = deserialize(next(m for m in ma if m.msgtype == IMAGE).data, IMAGE)
    assert (img.encoding, img.width, img.height, img.step) == ("bgr8", 384, 216, 384 * 3)
    # a single .db3 file opens too
    with BagReader(next((tmp_path / "db").glob("*.db3"))) as c:
        assert len(list(c.messages())) == len(ma)


def test_topic_discovery_from_the_calibration_and_by_name(tmp_path, demo_dir, calib):
    out_calib, _ = _make(demo_dir, calib, tmp_path / "bag", max_frames=1)
    with BagReader(tmp_path / "bag") as reader:
        topics = reader.topics
    by_file = find_camera_topics(topics, CAMS, out_calib, "bag")
    by_name = find_camera_topics(topics, CAMS, calib, "bag")  # Panoptic JSON: no topics in it
    for cam in CAMS:
        assert by_file[cam] == by_name[cam]
        assert by_name[cam].image == f"/cam_{cam}/image_raw/compressed"
        assert by_name[cam].info == f"/cam_{cam}/camera_info"
        assert by_name[cam].image_type == COMPRESSED_IMAGE
    # the calibration may name the raw topic: its image_transport /compressed sibling is taken
    raw_named = Calibration(out_calib.cameras, None, {c: f"/cam_{c}/image_raw" for c in CAMS}, {}, "raw.yaml")
    assert find_camera_topics(topics, CAMS, raw_named)["00_12"].image == "/cam_00_12/image_raw/compressed"
    # a topic the bag lacks: the error names the camera, the topic and the bag's topics
    wrong = Calibration(out_calib.cameras, None, {"00_06": "/rig/left/image"}, {}, "rig.yaml")
    with pytest.raises(BagError) as err:
        find_camera_topics(topics, CAMS, wrong, "bag")
    text = str(err.value)
    assert "'00_06'" in text and "/rig/left/image" in text and "rig.yaml" in text
    assert "/cam_00_03/image_raw/compressed (sensor_msgs/msg/CompressedImage)" in text
    with pytest.raises(BagError, match="no image topic mentions the camera name"):
        find_camera_topics(topics, ["00_30"], calib, "bag")


def test_missing_topic_and_missing_bag_errors_name_what_is_there(tmp_path, demo_dir, calib):
    _make(demo_dir, calib, tmp_path / "bag", max_frames=1)
    with BagReader(tmp_path / "bag") as reader, pytest.raises(BagError) as err:
        list(reader.messages(["/camera/left/image_raw"]))
    assert "/camera/left/image_raw" in str(err.value)
    assert "/cam_00_12/camera_info (sensor_msgs/msg/CameraInfo, 1 msgs)" in str(err.value)
    with pytest.raises(BagError, match="no such bag"):
        BagReader(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match=r"no metadata\.yaml"):
        BagReader(tmp_path / "empty")


def _zstd_bag(src: Path, dst: Path) -> None:
    """`src` rewritten as a rosbag2 folder `dst` with zstd-compressed chunks (ros2 bag record's
    zstd presets)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    from light3dpose_ros.bags.msgtypes import typestore

    with BagReader(src) as reader:
        msgs, topics = list(reader.messages()), dict(reader.topics)
    writer = Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    conns = {t: writer.add_connection(t, ty, typestore=typestore()) for t, ty in topics.items()}
    for m in msgs:
        writer.write(conns[m.topic], m.log_time_ns, m.data)
    writer.close()


@pytest.mark.parametrize("layout", ["file", "folder", "zstd folder"])
def test_truncated_mcap_gives_every_message_before_the_damage(tmp_path, demo_dir, calib, layout):
    """A single .mcap, a rosbag2 folder, a folder of zstd-compressed chunks (the scan
    decompresses them itself): cut at 60 %, each gives exactly the messages before the cut."""
    out = tmp_path / ("cut.mcap" if layout == "file" else "cut")
    # raw images (~250 kB each) and 256 kB chunks: the file holds many chunks
    if layout == "zstd folder":
        _make(demo_dir, calib, tmp_path / "src.mcap", compressed=False, max_frames=3, chunk_size=1 << 18)
        _zstd_bag(tmp_path / "src.mcap", out)
    else:
        _make(demo_dir, calib, out, compressed=False, max_frames=3, chunk_size=1 << 18)
    with BagReader(out) as reader:
        full = list(reader.messages())
    file = out if layout == "file" else next(out.glob("*.mcap*"))
    size = file.stat().st_size
    os.truncate(file, int(size * 0.6))
    reader = BagReader(out)
    assert reader.recovered and reader.damage is not None
    got = list(reader.messages())
    damage = reader.damage
    assert damage is not None and damage.file == file
    assert 0 < len(got) < len(full)
    # exactly a prefix of the intact bag (file order = log order here), bytes unchanged
    assert [(m.topic, m.log_time_ns, m.data) for m in got] == [
        (m.topic, m.log_time_ns, m.data) for m in full[: len(got)]
    ]
    assert damage.messages_read == len(got) and damage.last_log_time_ns == got[-1].log_time_ns
    assert damage.good_bytes is not None and 0 < damage.good_bytes < int(size * 0.6)
    assert damage.size == int(size * 0.6)
    text = str(damage)
    assert str(file) in text and f"intact up to byte {damage.good_bytes}" in text
    assert f"{len(got)} messages read" in text and "cut short" in text


def test_mcap_writer_output_decodes_with_the_mcap_library(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    people = [
        Skeleton3D(np.arange(42, dtype=float).reshape(14, 3) / 10, np.linspace(0, 1, 14), 0.8, 3),
        Skeleton3D(np.full((14, 3), np.nan), np.zeros(14), 0.1, -1),
    ]
    people[1].joints[0] = [1.0, 2.0, 3.0]
    path = tmp_path / "out.mcap"
    results = ResultTopics("/light3dpose", "world")
    with BagWriter(path) as w:
        results.declare(w)
        for k in range(3):
            results.write(w, 1000 + k, people[:k])
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 3 * 3
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {
            SKELETON_ARRAY,
            "visualization_msgs/msg/MarkerArray",
            "geometry_msgs/msg/PoseArray",
        }
        assert all(s.encoding == "ros2msg" for s in schemas.values())
        assert b"MSG: light3dpose_msgs/Skeleton3D" in schemas[SKELETON_ARRAY].data
        everything = list(reader.iter_decoded_messages())
    decoded = [d for d in everything if d[1].topic == "/light3dpose/skeletons"]
    poses = [d[3] for d in everything if d[1].topic == "/light3dpose/poses"]
    markers = [d[3] for d in everything if d[1].topic == "/light3dpose/markers"]
    assert [len(p.poses) for p in poses] == [0, 14, 15]  # missing joints are left out
    assert poses[2].poses[14].position.x == 1.0
    assert [len(m.markers) for m in markers] == [0, 3, 6]  # joints, limbs, label per person
    assert {m.ns for m in markers[2].markers} == {"person_3", "person_1"}
    assert [m.log_time for _, _, m, _ in decoded] == [1000, 1001, 1002]
    last = decoded[-1][3]
    assert last.header.stamp.nanosec == 1002 and last.header.frame_id == "world"
    assert [s.id for s in last.skeletons] == [3, -1]
    assert last.skeletons[0].joints[13].z == pytest.approx(4.1)
    assert np.isnan(last.skeletons[1].joints[5].x) and last.skeletons[1].joints[0].y == 2.0
    assert last.skeletons[0].layout == "cmu14"
    # the same file through rosbags: our reader, typed messages, back to Skeleton3D
    with BagReader(path) as r:
        assert not r.recovered  # rosbags reads the mcap library's index and summary
        msgs = list(r.messages(["/light3dpose/skeletons"]))
    back = skeletons_from_array(deserialize(msgs[2].data, SKELETON_ARRAY))
    np.testing.assert_allclose(back[0].joints, people[0].joints)
    np.testing.assert_allclose(back[0].joint_scores, people[0].joint_scores, rtol=1e-6)
    assert np.isnan(back[1].joints[1:]).all() and back[1].valid.sum() == 1
    with pytest.raises(BagWriteError, match="exists already"):
        BagWriter(path)


def test_contact_sheet_draws_the_projection_in_the_person_colour():
    from light3dpose_ros.geometry import Camera

    K = np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]])
    R, t = look_at([0.0, -4.0, 1.0], [0.0, 0.0, 1.0])
    cam = Camera("c", K, np.zeros(5), R, t, 320, 240)
    joints = np.full((14, 3), np.nan)
    joints[0] = [0.0, 0.0, 1.5]  # neck
    joints[1] = [0.0, 0.0, 1.7]  # nose
    joints[2] = [-0.3, 0.0, 1.5]  # r_shoulder
    person = Skeleton3D(joints, np.where(np.isnan(joints[:, 0]), 0, 1), 1.0, id=2)
    img = np.zeros((240, 320, 3), np.uint8)
    drawn = draw_skeletons(img, cam, [person])
    uv, _ = cam.project(joints[:3])
    r, g, b = person_color(2)
    expected = np.array([255 * b, 255 * g, 255 * r])
    for u, v in uv:
        assert np.abs(drawn[int(round(v)), int(round(u))].astype(float) - expected).max() <= 2
    mid = ((uv[0] + uv[2]) / 2).round().astype(int)  # on the neck-shoulder limb
    assert drawn[mid[1], mid[0]].max() > 100
    assert drawn[10, 10].max() == 0 and img.max() == 0  # input untouched, background black
    sheet = contact_sheet(
        {"a": img, "b": img, "c": img}, {"a": cam, "b": cam, "c": cam}, [person], tile_width=160
    )
    assert sheet.shape == (2 * 120 + 32, 2 * 160, 3)


def test_the_estimator_centres_the_grid_on_the_calibrations_space():
    """What replay and the nodes do: Estimator(..., space=calibration.space)."""
    from light3dpose_ros.calib.rig import Space
    from light3dpose_ros.config import EstimatorConfig
    from light3dpose_ros.estimator import Estimator, EstimatorError

    cfg = EstimatorConfig(model="identity")
    assert Estimator(cfg, {}, space=None).grid.shape == (32, 32, 16)
    est = Estimator(cfg, {}, space=Space((1.0, 2.0, 1.0), (4.0, 4.0, 2.0)))
    assert est.cfg.grid.center == (1.0, 2.0, 1.0) and cfg.grid.center == (0.0, 0.0, 1.2)
    # 4 m / 0.15 m = 26.7 voxels -> 28 (divisible by 4); 2 m -> 13.3 -> 16
    assert est.grid.shape == (28, 28, 16)
    # the model's divisor: a V2V pooling 3 times needs multiples of 8
    from light3dpose_ros.model.volumetric import VolumetricConfig, VolumetricNet

    deep = VolumetricConfig(v2v_depth=3)
    est = Estimator(
        cfg, {}, net=VolumetricNet(deep), net_cfg=deep, space=Space((0.0, 0.0, 1.0), (4.0, 4.0, 2.0))
    )
    assert est.grid.shape == (32, 32, 16)
    with pytest.raises(EstimatorError, match="space size: expected 3 numbers in"):
        Estimator(cfg, {}, space_size=[4.0, 0.0, 2.0])
