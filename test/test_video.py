"""`light3dpose video`: the demo frames written into real videos (PyAV, H.264) against `replay` of
the same frames; the TRC, C3D, JSONL, MCAP and overlay read back; `--offset` on a camera whose
frames are delayed by 0.2 s; the writers on their own; one-line errors. The real synchronizer and
Estimator run (CPU)."""

from __future__ import annotations

import json
from pathlib import Path

import av
import numpy as np
import pytest
from conftest import DEMO_CAMERAS, mcap_topic_counts, shipped_model
from video_files import FRAMES, RATE, demo_frames, write_video

from light3dpose_ros.bags.make_bag import BagOptions, make_bag
from light3dpose_ros.bags.replay import ReplayOptions, replay
from light3dpose_ros.calib.load import load_calibration
from light3dpose_ros.cli import main
from light3dpose_ros.config import Config
from light3dpose_ros.layout import CMU14_JOINTS
from light3dpose_ros.media.video import open_videos
from light3dpose_ros.standalone.outputs import OutputOptions, Outputs
from light3dpose_ros.standalone.video import synced_sets
from light3dpose_ros.types import Skeleton3D

DELAYED = "00_12"  # this camera's video starts 0.2 s (one frame) before the others


@pytest.fixture(scope="module")
def videos(tmp_path_factory, demo_dir) -> Path:
    """DIR/<cam>.mp4 of the demo frames (H.264 yuv420p); DELAYED's has one black frame in
    front."""
    d = tmp_path_factory.mktemp("videos")
    for cam in DEMO_CAMERAS:
        write_video(d / f"{cam}.mp4", demo_frames(demo_dir, cam), lead=int(cam == DELAYED))
    return d


@pytest.fixture(scope="module")
def lossless_videos(tmp_path_factory, demo_dir) -> Path:
    """The same as `videos`, lossless (.mkv)."""
    d = tmp_path_factory.mktemp("lossless")
    for cam in DEMO_CAMERAS:
        write_video(d / f"{cam}.mkv", demo_frames(demo_dir, cam), lead=int(cam == DELAYED), lossless=True)
    return d


def _replay_people(path: Path) -> list[list[np.ndarray]]:
    """Per set of a replay MCAP: each person's (14, 3) joints."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = []
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for *_, msg in reader.iter_decoded_messages(topics=["/light3dpose/skeletons"]):
            out.append([np.array([[p.x, p.y, p.z] for p in s.joints]) for s in msg.skeletons])
    return out


def _jsonl_people(path: Path) -> list[tuple[int, dict[int, np.ndarray]]]:
    """Per line: (stamp_ns, {id: (14, 3) joints, NaN = missing})."""
    out = []
    for line in path.read_text().splitlines():
        rec = json.loads(line)
        out.append(
            (
                rec["stamp_ns"],
                {
                    p["id"]: np.array([j[:3] if j else [np.nan] * 3 for j in p["joints"]])
                    for p in rec["people"]
                },
            )
        )
    return out


def _video(demo_dir: Path, videos: Path, out: Path, *outputs: str) -> None:
    rc = main(
        [
            "video",
            "--calibration",
            str(demo_dir / "camera_parameters.json"),
            "--videos",
            str(videos),
            "--offset",
            f"{DELAYED}=-0.2",
            "--no-track",
            "--no-progress",
            *[a.replace("OUT", str(out)) for a in outputs],
        ]
    )
    assert rc == 0


@pytest.fixture(scope="module")
def runs(tmp_path_factory, demo_dir, lossless_videos):
    """replay of a bag of the demo frames (raw bgr8 images) and `video` of the same frames in
    lossless videos (the delayed camera put back with --offset), with every output."""
    if not shipped_model():
        pytest.skip("no shipped volumetric model: nobody to compare")
    tmp = tmp_path_factory.mktemp("video_run")
    calib = load_calibration(demo_dir / "camera_parameters.json")
    bag_calib, _ = make_bag(
        demo_dir,
        tmp / "bag",
        calib,
        list(DEMO_CAMERAS),
        BagOptions(scale=0.5, max_frames=FRAMES, compressed=False),
    )
    cfg = Config()
    cfg.estimator.tracker.enabled = False  # the demo frames are unrelated moments
    replay(tmp / "bag", tmp / "replay.mcap", bag_calib, cfg, ReplayOptions(progress=False))
    _video(
        demo_dir,
        lossless_videos,
        tmp / "out",
        "-o",
        "OUT/res.mcap",
        "--include-images",
        "--jsonl",
        "OUT/res.jsonl",
        "--trc",
        "OUT/res.trc",
        "--c3d",
        "OUT/res.c3d",
        "--overlay",
        "OUT/sheets.mp4",
    )
    return _replay_people(tmp / "replay.mcap"), tmp / "out"


def _matched(
    video: list[tuple[int, dict[int, np.ndarray]]], replayed: list[list[np.ndarray]]
) -> list[np.ndarray]:
    """Per person of the video run: its joints' distances (m) to the nearest replay person,
    over the joints both found."""
    out = []
    for (_, people), expected in zip(video, replayed):
        for joints in people.values():
            dist = [np.nanmean(np.linalg.norm(joints - e, axis=1)) for e in expected]
            e = expected[int(np.argmin(dist))]
            both = np.isfinite(joints[:, 0]) & np.isfinite(e[:, 0])
            assert both.sum() >= 12
            out.append(np.linalg.norm(joints[both] - e[both], axis=1))
    return out


@pytest.mark.slow
def test_video_finds_the_people_replay_finds_within_2_cm(runs):
    replayed, out = runs
    video = _jsonl_people(out / "res.jsonl")
    assert [stamp for stamp, _ in video] == [k * 200_000_000 for k in range(FRAMES)]
    assert [len(p) for _, p in video] == [len(p) for p in replayed] == [3] * FRAMES
    for d in _matched(video, replayed):
        assert d.max() < 0.02


@pytest.mark.slow
def test_h264_video_within_2_cm_but_for_ambiguous_joints(runs, demo_dir, videos, tmp_path):
    """Lossy H.264 (yuv420p, crf 12) changes pixels: the same people, nearly every joint within
    2 cm; a few ambiguous joints move further, as they do between raw and JPEG q90 images."""
    replayed, _ = runs
    _video(demo_dir, videos, tmp_path, "--jsonl", "OUT/h264.jsonl", "--duration", "0.3")
    video = _jsonl_people(tmp_path / "h264.jsonl")
    assert [s for s, _ in video] == [0, 200_000_000]  # --duration 0.3: two sets
    replayed = replayed[:2]
    assert [len(p) for _, p in video] == [len(p) for p in replayed]
    d = np.concatenate(_matched(video, replayed))
    # 72 of the 84 joints are within 2 cm here; a run on a loaded CPU can move one more
    # ambiguous joint (OpenVINO's threads may sum in another order), so the bound leaves room
    assert np.median(d) < 0.01 and np.mean(d < 0.02) >= 0.8


def _read_trc(path: Path) -> tuple[list[str], dict[str, str], list[str], np.ndarray, list[float]]:
    lines = path.read_text().split("\n")
    head = dict(zip(lines[1].split("\t"), lines[2].split("\t")))
    names = lines[3].split("\t")[2::3]
    rows = [r.split("\t") for r in lines[6:] if r]
    values = np.array([[float(v) if v else np.nan for v in r[2:]] for r in rows])
    return lines[0].split("\t"), head, names, values, [float(r[1]) for r in rows]


@pytest.mark.slow
def test_trc_per_person_read_back(runs):
    _, out = runs
    video = _jsonl_people(out / "res.jsonl")
    ids = sorted({pid for _, people in video for pid in people})
    assert sorted(p.name for p in out.glob("*.trc")) == [f"res_P{i}.trc" for i in ids]
    for pid in ids:
        first, head, names, values, times = _read_trc(out / f"res_P{pid}.trc")
        assert first == ["PathFileType", "4", "(X/Y/Z)", f"res_P{pid}.trc"]
        assert head == {
            "DataRate": "5",
            "CameraRate": "5",
            "NumFrames": str(FRAMES),
            "NumMarkers": "14",
            "Units": "m",
            "OrigDataRate": "5",
            "OrigDataStartFrame": "1",
            "OrigNumFrames": str(FRAMES),
        }
        assert names == list(CMU14_JOINTS)
        assert times == pytest.approx([k / RATE for k in range(FRAMES)])
        for row, (_, people) in zip(values, video):
            want = people[pid][:, [1, 2, 0]].ravel()  # OpenSim: Y up
            np.testing.assert_allclose(row, want, atol=1e-6)  # NaN where missing, both


@pytest.mark.slow
def test_c3d_read_back_with_ezc3d(runs):
    import ezc3d

    _, out = runs
    video = _jsonl_people(out / "res.jsonl")
    ids = sorted({pid for _, people in video for pid in people})
    c3d = ezc3d.c3d(str(out / "res.c3d"))
    labels = c3d["parameters"]["POINT"]["LABELS"]["value"]
    assert labels == [f"P{i}_{j}" for i in ids for j in CMU14_JOINTS]
    assert c3d["parameters"]["POINT"]["RATE"]["value"][0] == RATE
    assert c3d["parameters"]["POINT"]["UNITS"]["value"] == ["m"]
    points = c3d["data"]["points"]
    assert points.shape == (4, 14 * len(ids), FRAMES)
    for f, (_, people) in enumerate(video):
        for k, pid in enumerate(ids):
            got = points[:3, 14 * k : 14 * (k + 1), f].T
            np.testing.assert_allclose(got, people[pid], atol=1e-6)  # float32 in the file


@pytest.mark.slow
def test_mcap_and_overlay_hold_every_set(runs):
    _, out = runs
    counts = mcap_topic_counts(out / "res.mcap")
    assert counts["/light3dpose/skeletons"] == counts["/light3dpose/markers"] == FRAMES
    assert counts["/tf_static"] == 1
    assert all(
        counts[f"/cam_{c}/image_raw/compressed"] == counts[f"/cam_{c}/camera_info"] == FRAMES
        for c in DEMO_CAMERAS
    )
    with av.open(str(out / "sheets.mp4")) as c:
        frames = list(c.decode(c.streams.video[0]))
    assert [round(float(f.time), 3) for f in frames] == [k / RATE for k in range(FRAMES)]
    assert frames[0].width == 3 * 640 and frames[0].to_ndarray().std() > 20
    assert not list(out.glob(".*partial"))  # no temporary left behind


def test_offset_puts_the_delayed_camera_back_into_the_right_sets(videos):
    """DELAYED's frame k + 1 shows the moment of the others' frame k: only with its offset of
    -0.2 s do the sets hold one moment (no inference here: the sets themselves)."""

    def sets(offsets: dict[str, float]) -> list[dict[str, int]]:
        files = open_videos({c: videos / f"{c}.mp4" for c in DEMO_CAMERAS}, offsets)
        return [{c: f.index for c, f in s.items.items()} for s in synced_sets(files, 10, 0.05, 0)]

    right = [{c: k + (c == DELAYED) for c in DEMO_CAMERAS} for k in range(FRAMES)]
    assert sets({DELAYED: -0.2}) == right
    wrong = sets({})
    assert len(wrong) == FRAMES and all(s[DELAYED] == s["00_03"] for s in wrong)
    assert wrong != right


def test_start_duration_and_stamps_from_pts(tmp_path, demo_dir):
    """Stamps are the file's PTS (0 at its first frame) plus the offset; --start/--duration
    bound the rig time."""
    frames = demo_frames(demo_dir, "00_03", 2)
    path = write_video(tmp_path / "a.mp4", frames * 3, rate=10)  # 6 frames, 0.1 s apart
    files = open_videos({"a": path}, {"a": 1.0}, start_s=1.15, end_s=1.45)
    assert [(f.index, f.stamp_ns) for f in files["a"]] == [
        (2, 1_200_000_000),
        (3, 1_300_000_000),
        (4, 1_400_000_000),
    ]


def test_start_far_into_a_file_seeks_and_keeps_frame_numbers(tmp_path):
    """--start past 2 s seeks to a keyframe before it; frames keep their numbers in the file."""
    frames = [np.full((108, 192, 3), 4 * k, np.uint8) for k in range(40)]  # 4 s at 10 fps
    path = write_video(tmp_path / "long.mp4", frames, rate=10)
    got = [
        (f.index, f.stamp_ns, int(f.image().mean() + 0.5))
        for f in open_videos({"a": path}, start_s=2.5, end_s=2.8)["a"]
    ]
    assert got == [(k, k * 100_000_000, 4 * k) for k in (25, 26, 27)]


def _person(pid: int, shift: float, missing: tuple[int, ...] = ()) -> Skeleton3D:
    joints = np.arange(42, dtype=float).reshape(14, 3) / 10 + shift
    joints[list(missing)] = np.nan
    return Skeleton3D(joints, np.ones(14), 1.0, id=pid)


def test_writers_units_axes_person_and_missing_joints(tmp_path):
    """--units mm, --trc-axes world, --person, a person absent from a set: empty TRC fields,
    NaN C3D points; never an input overwritten."""
    import ezc3d

    calib_file = tmp_path / "rig.yaml"
    calib_file.write_text("not read here")
    o = OutputOptions(
        trc=tmp_path / "p.trc",
        c3d=tmp_path / "all.c3d",
        person=7,
        units="mm",
        trc_axes="world",
        jsonl=tmp_path / "r.jsonl",
    )
    outputs = Outputs(o, {}, [calib_file])
    outputs.write(0, [_person(7, 0.0, missing=(3,)), _person(9, 1.0)], 2)
    outputs.write(40_000_000, [_person(9, 1.0)], 2)
    assert not (tmp_path / "p.trc").exists()  # written when closed
    written = outputs.close()
    assert sorted(p.name for p in written) == ["all.c3d", "p.trc", "r.jsonl"]
    _, head, _, values, times = _read_trc(tmp_path / "p.trc")
    assert head["Units"] == "mm" and head["DataRate"] == "25" and times == [0.0, 0.04]
    want = np.arange(42, dtype=float) * 100
    want[9:12] = np.nan
    np.testing.assert_allclose(values[0], want)
    assert np.isnan(values[1]).all()  # person 7 absent from set 2
    text = (tmp_path / "p.trc").read_text().split("\n")
    assert text[7].split("\t")[2:] == [""] * 42  # ... as empty fields
    c3d = ezc3d.c3d(str(tmp_path / "all.c3d"))
    assert c3d["parameters"]["POINT"]["UNITS"]["value"] == ["mm"]
    pts = c3d["data"]["points"]
    assert pts.shape == (4, 28, 2) and np.isnan(pts[:3, 3, 0]).all()
    assert np.isnan(pts[:3, :14, 1]).all() and np.isfinite(pts[:3, 14:, :]).all()
    np.testing.assert_allclose(pts[:3, 14, 1], [1000, 1100, 1200], atol=1e-3)
    with pytest.raises(ValueError, match="the --jsonl is the input"):
        Outputs(OutputOptions(jsonl=calib_file), {}, [calib_file])
    assert calib_file.read_text() == "not read here"


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["--video", "00_03=missing.mp4", "--video", "00_06=missing2.mp4", "--jsonl", "o.jsonl"],
            "camera 00_03: missing.mp4: no such video file",
        ),
        (
            ["--video", "cam9=a.mp4", "--video", "00_06=b.mp4", "--jsonl", "o.jsonl"],
            "camera(s) ['cam9'] not in",
        ),
        (["--videos", "VIDEOS", "--jsonl", "VIDEOS/00_03.mp4"], "the --jsonl is the input"),
        (["--videos", "VIDEOS"], "nothing to write"),
        (
            ["--videos", "VIDEOS", "--jsonl", "o.jsonl", "--include-images"],
            "--include-images: the images go into the MCAP",
        ),
        (
            ["--videos", "VIDEOS", "--jsonl", "o.jsonl", "--person", "1"],
            "--person 1: picks the person of --trc",
        ),
        (
            ["--videos", "VIDEOS", "--offset", "00_03=soon", "--jsonl", "o.jsonl"],
            "--offset 00_03: expected seconds, got 'soon'",
        ),
    ],
)
def test_bad_input_is_one_line_and_rc_2(tmp_path, demo_dir, videos, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    argv = [a.replace("VIDEOS", str(videos)) for a in argv]
    rc = main(["video", "--calibration", str(demo_dir / "camera_parameters.json"), *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "o.jsonl").exists()


FAST = {"estimator": {"model": "identity", "views2d": {"input_width": 328, "input_height": 184}}}
"""The untrained "identity" vote on small 2D inputs: sets are counted, not people."""


def test_every_nth_set(tmp_path, demo_dir, videos):
    import yaml

    (tmp_path / "fast.yaml").write_text(yaml.safe_dump(FAST))
    _video(
        demo_dir,
        videos,
        tmp_path,
        "--every",
        "2",
        "--config",
        str(tmp_path / "fast.yaml"),
        "--jsonl",
        "OUT/every.jsonl",
        "--cameras",
        "00_03,00_06,00_12",
    )
    stamps = [s for s, _ in _jsonl_people(tmp_path / "every.jsonl")]
    assert stamps == [0, 400_000_000]  # sets 0 and 2 of 3


@pytest.mark.integration
@pytest.mark.skipif(not shipped_model(), reason="no shipped volumetric model")
def test_sigterm_mid_run_keeps_complete_outputs_and_foxglove_shows_the_run(tmp_path, demo_dir):
    """`video --foxglove` of a still scene, tracked: a WebSocket client sees the tracked people;
    SIGTERM then stops the run: rc 130, and the JSONL and the TRC of person 0 hold every set
    before it, complete, with the same ids from the set where the tracks are born."""
    import os
    import re
    import signal
    import struct
    import subprocess
    import sys

    from conftest import REPO
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    cams = ("00_03", "00_06", "00_12")
    for cam in cams:  # 12 frames: far longer than the test
        write_video(tmp_path / f"{cam}.mp4", demo_frames(demo_dir, cam, 1) * 12)
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "light3dpose_ros.cli",
            "video",
            "--calibration",
            str(demo_dir / "camera_parameters.json"),
            "--videos",
            str(tmp_path),
            "--foxglove",
            "127.0.0.1:0",
            "--jsonl",
            str(tmp_path / "out.jsonl"),
            "--trc",
            str(tmp_path / "out.trc"),
            "--person",
            "0",
            "--no-progress",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert proc.stderr is not None  # a pipe
    try:
        url = None
        while url is None:
            line = proc.stderr.readline()
            assert line, "video ended early"
            m = re.search(r"Foxglove live view on (ws://127\.0\.0\.1:\d+)", line)
            url = m.group(1) if m else None
        with connect(url, subprotocols=[Subprotocol("foxglove.sdk.v1")], max_size=None) as ws:
            topic_id = None
            while topic_id is None:
                msg = json.loads(ws.recv(timeout=60))
                topic_id = next(
                    (c["id"] for c in msg.get("channels", []) if c["topic"] == "/light3dpose/skeletons"), None
                )
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": topic_id}]}))
            seen = None
            while seen is None:
                msg = ws.recv(timeout=120)
                if isinstance(msg, bytes) and msg[0] == 1:
                    assert struct.unpack_from("<I", msg, 1)[0] == 7
                    seen = json.loads(msg[13:])["people"] or None
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "interrupted: the outputs hold every set before it" in err and "Traceback" not in err
    lines = [json.loads(line) for line in (tmp_path / "out.jsonl").read_text().splitlines()]
    assert 2 <= len(lines) < 12
    ids = [sorted(p["id"] for p in rec["people"]) for rec in lines]
    born = next(i for i, x in enumerate(ids) if x)
    assert ids[:born] == [[]] * born and born >= 1  # birth_frames: reported later
    assert all(x == ids[born] for x in ids[born:]) and 0 in ids[born]  # still scene, same ids
    _, head, _, values, _ = _read_trc(tmp_path / "out.trc")
    assert int(head["NumFrames"]) == len(values) == len(lines)
    assert np.isnan(values[:born]).all() and np.isfinite(values[born:]).any(axis=1).all()
    assert not list(tmp_path.glob(".*partial"))


def test_video_of_a_size_no_camera_has_is_one_line(tmp_path, demo_dir, capsys):
    """Frames that are no uniform rescale of the calibrated size: refused at the start, naming
    the file (not a warning per frame)."""
    import yaml

    (tmp_path / "fast.yaml").write_text(yaml.safe_dump(FAST))
    frames = [np.zeros((400, 400, 3), np.uint8)]
    for cam in ("00_03", "00_06"):
        write_video(tmp_path / f"{cam}.mp4", frames)
    rc = main(
        [
            "video",
            "--calibration",
            str(demo_dir / "camera_parameters.json"),
            "--videos",
            str(tmp_path),
            "--config",
            str(tmp_path / "fast.yaml"),
            "--jsonl",
            str(tmp_path / "o.jsonl"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "00_03.mp4: 400x400 frames: camera '00_03'" in err
    assert "not a uniform rescale" in err and not (tmp_path / "o.jsonl").exists()
