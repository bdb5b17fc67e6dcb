"""`light3dpose replay`: make-bag -> replay -> the output MCAP read back with the `mcap` library;
a truncated bag; a missing topic. The real synchronizer and Estimator run (CPU)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import DEMO_CALIB, read_image, shipped_model

from light3dpose_ros.bags.make_bag import BagOptions, make_bag
from light3dpose_ros.bags.msgtypes import IMAGE_TYPES, deserialize
from light3dpose_ros.bags.reader import BagReader
from light3dpose_ros.bags.replay import ReplayOptions, replay
from light3dpose_ros.calib.load import load_calibration
from light3dpose_ros.calib.ours import save_calibration
from light3dpose_ros.cli import main
from light3dpose_ros.config import Config
from light3dpose_ros.msgs.stamps import stamp_to_ns

CAMS = ["00_03", "00_06", "00_12", "00_13", "00_23"]
FRAMES = 2


def _decoded(path: Path) -> dict[str, list[tuple[int, object]]]:
    """topic -> [(log_time, decoded message)] read with the mcap library's ROS 2 decoder."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[tuple[int, object]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_summary() is not None  # finalized: summary + footer present
        for _, channel, message, msg in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, msg))
    return out


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.fixture(scope="module")
def round_trip(tmp_path_factory, demo_dir):
    """The demo frames through make-bag (jittered stamps) and replay, once for this module."""
    tmp = tmp_path_factory.mktemp("replay")
    calib = load_calibration(demo_dir / "camera_parameters.json")
    bag_calib, _ = make_bag(
        demo_dir, tmp / "bag", calib, CAMS, BagOptions(scale=0.5, max_frames=FRAMES, jitter_ms=10.0)
    )
    cfg = Config()
    cfg.estimator.tracker.enabled = False  # the demo frames are unrelated moments
    cfg.estimator.model = "" if shipped_model() else "identity"
    if not shipped_model():
        cfg.estimator.decode.min_score = 0.0  # the identity net scores under 0.5
    result = replay(
        tmp / "bag",
        tmp / "out.mcap",
        bag_calib,
        cfg,
        ReplayOptions(png=tmp / "sheet.png", include_inputs=True, progress=False),
    )
    with BagReader(tmp / "bag") as reader:
        inputs = list(reader.messages())
    return result, _decoded(tmp / "out.mcap"), inputs, tmp


def test_one_result_per_synchronized_set_stamped_like_its_inputs(round_trip):
    result, out, inputs, _ = round_trip
    # the set's stamp is its newest image's stamp (jitter: each camera is offset by <= 10 ms)
    frames: dict[int, list[int]] = {}
    for m in inputs:
        if m.msgtype in IMAGE_TYPES:
            s = stamp_to_ns(deserialize(m.data, m.msgtype).header.stamp)
            frames.setdefault(round((s - 1_700_000_000 * 10**9) / 2e8), []).append(s)
    assert sorted(frames) == list(range(FRAMES)) and all(len(v) == 5 for v in frames.values())
    expected = [max(frames[k]) for k in range(FRAMES)]
    assert len(set(min(v) for v in frames.values()) - set(expected)) == FRAMES  # jitter is real
    assert result.stamps == expected
    assert result.damage is None and result.skipped == 0
    assert result.sync_stats["sets"] == FRAMES and result.sync_stats["queued"] == 0
    assert all(v == 0 for k, v in result.sync_stats.items() if k.startswith("drop_"))
    for topic in ("/light3dpose/markers", "/light3dpose/poses", "/light3dpose/skeletons"):
        assert [t for t, _ in out[topic]] == expected, topic
    for _, msg in out["/light3dpose/skeletons"] + out["/light3dpose/poses"]:
        assert msg.header.frame_id == "world"
    assert [_stamp(m) for _, m in out["/light3dpose/skeletons"]] == expected
    assert [_stamp(m) for _, m in out["/light3dpose/poses"]] == expected
    people = [len(m.skeletons) for _, m in out["/light3dpose/skeletons"]]
    assert people == result.people
    # PoseArray: every found joint of every person; markers: the node's builders
    for (_, sk), (_, poses), (_, markers) in zip(
        out["/light3dpose/skeletons"], out["/light3dpose/poses"], out["/light3dpose/markers"]
    ):
        joints = [p for s in sk.skeletons for p in s.joints if np.isfinite(p.x)]
        assert len(poses.poses) == len(joints)
        assert {m.ns for m in markers.markers if m.action == 0} == {
            f"person_{i}" for i in range(len(sk.skeletons))
        }


def test_inputs_are_copied_and_the_rig_is_in_tf_static(round_trip):
    _, out, inputs, _ = round_trip
    for m in inputs:
        assert m.topic in out
    image_topic = "/cam_00_12/image_raw/compressed"
    assert [t for t, _ in out[image_topic]] == [m.log_time_ns for m in inputs if m.topic == image_topic]
    ((_, tf),) = out["/tf_static"]
    frames = {t.child_frame_id: t for t in tf.transforms}
    assert set(frames) == {f"cam_{c}" for c in CAMS}
    assert all(t.header.frame_id == "world" for t in tf.transforms)
    calib = load_calibration(DEMO_CALIB)
    t = frames["cam_00_06"].transform.translation
    np.testing.assert_allclose([t.x, t.y, t.z], calib.cameras["00_06"].center, atol=1e-9)


def test_contact_sheet_has_every_view(round_trip):
    result, _, _, tmp = round_trip
    assert result.png == tmp / "sheet.png"
    sheet = read_image(result.png)
    assert sheet.shape == (2 * 360 + 32, 3 * 640, 3)  # 5 views of 960x540 in a 3 x 2 grid
    assert sheet[:360, :640].std() > 20  # a real image, not a blank tile


@pytest.mark.skipif(
    not shipped_model(),
    reason="no shipped volumetric model yet (light3dpose_ros/shipped/*.pt, written by the training session)",
)
def test_three_people_in_the_demo_frames(round_trip):
    result, out, _, _ = round_trip
    assert result.people == [3] * FRAMES
    for _, msg in out["/light3dpose/skeletons"]:
        for person in msg.skeletons:
            assert sum(np.isfinite(p.x) for p in person.joints) >= 8


def test_truncated_bag_reports_the_damage_and_keeps_the_sets_before_it(tmp_path, demo_dir, capsys):
    calib = load_calibration(demo_dir / "camera_parameters.json")
    bag = tmp_path / "cut.mcap"
    bag_calib, stamps = make_bag(
        demo_dir, bag, calib, CAMS, BagOptions(scale=0.25, max_frames=3, compressed=False, chunk_size=1 << 18)
    )
    save_calibration(bag_calib, tmp_path / "calib.yaml")
    os.truncate(bag, int(bag.stat().st_size * 0.55))
    # the complete sets in what is left: frames whose 5 images all lie before the damage
    with BagReader(bag) as reader:
        left = [m for m in reader.messages() if m.msgtype in IMAGE_TYPES]
    complete = [s for s in stamps if sum(m.log_time_ns == s for m in left) == len(CAMS)]
    assert 1 <= len(complete) < len(stamps)
    cfg = tmp_path / "fast.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {"estimator": {"model": "identity", "views2d": {"input_width": 328, "input_height": 184}}}
        )
    )
    out = tmp_path / "out.mcap"
    rc = main(
        [
            "replay",
            str(bag),
            "-o",
            str(out),
            "--calibration",
            str(tmp_path / "calib.yaml"),
            "--config",
            str(cfg),
            "--no-track",
            "--no-progress",
        ]
    )
    err = capsys.readouterr()
    assert rc == 1
    assert "damaged bag" in err.err and str(bag) in err.err and "intact up to byte" in err.err
    assert f"the MCAP holds the {len(complete)} sets before it" in err.err
    assert f"MCAP: {out.resolve()}" in err.out
    decoded = _decoded(out)
    assert [t for t, _ in decoded["/light3dpose/skeletons"]] == complete
    assert [t for t, _ in decoded["/light3dpose/markers"]] == complete


def test_missing_topic_names_the_topics_in_the_bag(tmp_path, demo_dir, capsys):
    calib = load_calibration(demo_dir / "camera_parameters.json")
    bag_calib, _ = make_bag(demo_dir, tmp_path / "bag", calib, CAMS[:2], BagOptions(scale=0.1, max_frames=1))
    bag_calib.image_topics["00_06"] = "/left/image_raw"
    save_calibration(bag_calib, tmp_path / "calib.yaml")
    rc = main(
        [
            "replay",
            str(tmp_path / "bag"),
            "-o",
            str(tmp_path / "out.mcap"),
            "--calibration",
            str(tmp_path / "calib.yaml"),
            "--cameras",
            "00_03,00_06",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2
    assert "camera '00_06': image topic '/left/image_raw'" in err
    assert "/cam_00_06/image_raw/compressed (sensor_msgs/msg/CompressedImage)" in err
    assert "/cam_00_03/camera_info (sensor_msgs/msg/CameraInfo)" in err
    assert not (tmp_path / "out.mcap").exists()


def test_replay_is_deterministic(tmp_path, demo_dir):
    """Two runs over one bag write the same result bytes (one untracked Estimator, so the
    check covers reading, synchronizing, decoding, inference and writing, not model loading)."""
    from light3dpose_ros.estimator import Estimator

    calib = load_calibration(demo_dir / "camera_parameters.json")
    bag_calib, _ = make_bag(
        demo_dir, tmp_path / "bag", calib, CAMS[:3], BagOptions(scale=0.25, max_frames=2, jitter_ms=5.0)
    )
    cfg = Config()
    cfg.estimator.model = "identity"
    cfg.estimator.tracker.enabled = False
    cfg.estimator.views2d.input_width, cfg.estimator.views2d.input_height = 328, 184
    est = Estimator(cfg.estimator, bag_calib.cameras)
    runs = []
    for k in range(2):
        res = replay(
            tmp_path / "bag",
            tmp_path / f"out{k}.mcap",
            bag_calib,
            cfg,
            ReplayOptions(progress=False),
            estimator=est,
        )
        assert len(res.stamps) == 2
        with BagReader(tmp_path / f"out{k}.mcap") as reader:
            runs.append([(m.topic, m.log_time_ns, m.data) for m in reader.messages()])
    assert runs[0] == runs[1] and len(runs[0]) == 3 * 2


def test_min_cameras_above_the_cameras_in_the_bag_warns_and_uses_all(tmp_path, demo_dir, caplog):
    """The nodes' rule (sync.usable_min_cameras): a warning, then complete sets."""
    calib = load_calibration(demo_dir / "camera_parameters.json")
    bag_calib, stamps = make_bag(
        demo_dir, tmp_path / "bag", calib, CAMS[:2], BagOptions(scale=0.1, max_frames=1)
    )
    cfg = Config()
    cfg.estimator.model = "identity"
    cfg.estimator.views2d.input_width, cfg.estimator.views2d.input_height = 328, 184
    cfg.sync.min_cameras = 5
    with caplog.at_level("WARNING"):
        result = replay(
            tmp_path / "bag", tmp_path / "out.mcap", bag_calib, cfg, ReplayOptions(progress=False)
        )
    assert "min_cameras 5 > 2 usable cameras: using all" in caplog.messages
    assert result.stamps == stamps
