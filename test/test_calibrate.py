"""`light3dpose calibrate`: board views rendered through our own camera model (distortion
included) for a 4-camera rig, calibrated back; error messages; print-board."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from conftest import read_image

from light3dpose_ros.calib.load import load_calibration
from light3dpose_ros.calib.ours import save_calibration
from light3dpose_ros.calib.rig import Calibration
from light3dpose_ros.calibrate.board import Board
from light3dpose_ros.calibrate.render import (
    BoardScene,
    board_rig,
    board_scene,
    people_rig,
    perturbed,
    relative_errors,
    similarity_errors,
    walkers_scene,
)
from light3dpose_ros.calibrate.rig import RigError, Views, calibrate_rig
from light3dpose_ros.cli import main
from light3dpose_ros.geometry import Camera, look_at

BOARD = Board("charuco", (7, 5), 0.1, 0.075, "DICT_5X5_100")
BOARD_ARGS = ["--squares", "7x5", "--square-size", "0.1", "--marker-size", "0.075"]
FRAMES = 33
SIZE = (960, 720)


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[BoardScene, Path]:
    """The rendered session, also written as make-bag folders <cam>/<cam>_<frame>.png."""
    rng = np.random.default_rng(2)
    sc = board_scene(rng, BOARD, board_rig(rng, SIZE), FRAMES)
    root = tmp_path_factory.mktemp("board") / "images"
    for cam in sc.cameras:
        (root / cam.name).mkdir(parents=True)
    for (name, f), img in sc.images.items():
        cv2.imwrite(str(root / name / f"{name}_{f:04d}.png"), img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    return sc, root


@pytest.fixture(scope="module")
def views(scene: tuple[BoardScene, Path]) -> Views:
    sc, _ = scene
    det = BOARD.detector()
    found = {}
    for (name, f), img in sc.images.items():
        d = det(img)
        if d is not None:
            found[name, f"{f:04d}"] = d
    return Views(
        [c.name for c in sc.cameras],
        [f"{f:04d}" for f in range(FRAMES)],
        {c.name: SIZE for c in sc.cameras},
        found,
    )


def _angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))


def test_board_recovers_intrinsics_relative_poses_and_world_frame(
    scene: tuple[BoardScene, Path], views: Views
) -> None:
    sc, _ = scene
    res = calibrate_rig(BOARD, views, world_frame="0")
    est = [res.calibration.cameras[c.name] for c in sc.cameras]
    for e, c in zip(est, sc.cameras):
        assert np.all(np.abs(np.diag(e.K)[:2] / np.diag(c.K)[:2] - 1) < 0.005), (c.name, e.K)
        assert np.all(np.abs(e.K[:2, 2] / c.K[:2, 2] - 1) < 0.005), (c.name, e.K)
        # world frame as specified (board 0 face up at the origin): absolute centres
        assert np.linalg.norm(e.center - c.center) < 0.005, c.name
    for r in res.reports:
        assert r.rms_after <= 0.3 and r.rms_after < r.rms_before, r
    rot, pos = relative_errors(est, sc.cameras)
    assert rot < 0.1 and pos < 0.005, (rot, pos)
    assert not res.warnings


def test_world_height_and_frame_choice(views: Views) -> None:
    low = calibrate_rig(BOARD, views, world_frame="0")
    high = calibrate_rig(BOARD, views, world_frame="0", world_height=0.75)
    for name in views.cameras:
        shift = high.calibration.cameras[name].center - low.calibration.cameras[name].center
        assert np.allclose(shift, [0, 0, 0.75], atol=1e-6)
    default = calibrate_rig(BOARD, views)  # the frame seen by the most cameras
    seen = {f: sum((c, f) in views.detections for c in views.cameras) for f in views.frames}
    assert seen[default.world_frame] == max(seen.values())
    with pytest.raises(RigError, match="--world-frame 99: no such frame"):
        calibrate_rig(BOARD, views, world_frame="99")


def test_given_intrinsics_are_held(scene: tuple[BoardScene, Path], views: Views) -> None:
    sc, _ = scene
    given = {c.name: c for c in sc.cameras}
    res = calibrate_rig(BOARD, views, intrinsics=given, world_frame="0")
    for c in sc.cameras:
        e = res.calibration.cameras[c.name]
        assert np.array_equal(e.K, c.K) and np.array_equal(e.dist, c.dist)
        assert np.linalg.norm(e.center - c.center) < 0.005
    assert all(r.intrinsics_rms is None for r in res.reports)
    # given intrinsics 1 % off: held, they cost accuracy; --refine-intrinsics mends them
    off = {
        c.name: c.with_intrinsics(c.K * [[1.01], [1.01], [1]], c.dist, c.width, c.height) for c in sc.cameras
    }
    held = calibrate_rig(BOARD, views, intrinsics=off, world_frame="0")
    mended = calibrate_rig(BOARD, views, intrinsics=off, refine_intrinsics=True, world_frame="0")
    for c in sc.cameras:
        assert held.calibration.cameras[c.name].K[0, 0] == off[c.name].K[0, 0]
        assert abs(mended.calibration.cameras[c.name].K[0, 0] / c.K[0, 0] - 1) < 0.005
    assert max(r.rms_after for r in mended.reports) < max(r.rms_after for r in held.reports)


def test_cli_writes_the_rig_yaml_and_png(
    scene: tuple[BoardScene, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sc, root = scene
    out, png = tmp_path / "rig.yaml", tmp_path / "rig.png"
    rc = main(
        [
            "calibrate",
            "board",
            "--images",
            str(root),
            "-o",
            str(out),
            "--png",
            str(png),
            "--world-frame",
            "0",
            "--no-progress",
            *BOARD_ARGS,
        ]
    )
    text = capsys.readouterr().out
    assert rc == 0
    assert "RMS after" in text and "cam3" in text
    calib = load_calibration(out)
    assert sorted(calib.cameras) == [c.name for c in sc.cameras]
    for c in sc.cameras:
        assert np.linalg.norm(calib.cameras[c.name].center - c.center) < 0.005
    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] > 300 and img.std() > 5
    # never over an input
    assert main(["calibrate", "board", "--images", str(root), "-o", str(root), *BOARD_ARGS]) == 2


def test_errors_name_the_cause(
    scene: tuple[BoardScene, Path], views: Views, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _sc, root = scene
    # a board never found: the message names the board settings
    rc = main(
        [
            "calibrate",
            "board",
            "--images",
            str(root),
            "-o",
            str(tmp_path / "x.yaml"),
            "--no-progress",
            "--squares",
            "7x5",
            "--square-size",
            "0.1",
            "--marker-size",
            "0.075",
            "--dictionary",
            "DICT_4X4_50",
            "--cameras",
            "cam0",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "never found" in err and "DICT_4X4_50" in err and "Traceback" not in err
    # a camera that never saw the board
    blind = Views(
        [*views.cameras, "cam9"], views.frames, {**views.sizes, "cam9": SIZE}, views.detections, {"cam9": 12}
    )
    with pytest.raises(RigError, match=r"cam9 never saw the board \(in 12 image"):
        calibrate_rig(BOARD, blind)
    # two groups that never saw the board at the same instant: both are named
    half = len(views.frames) // 2
    split = {
        k: d
        for k, d in views.detections.items()
        if (k[0] in ("cam0", "cam1")) == (views.frames.index(k[1]) < half)
    }
    with pytest.raises(RigError, match=r"\{cam\d, cam\d\} and \{cam\d, cam\d\}") as info:
        calibrate_rig(BOARD, Views(views.cameras, views.frames, views.sizes, split))
    assert all(c in str(info.value) for c in views.cameras)
    # too few views for intrinsics
    keep = [k for k in views.detections if k[0] == "cam2"][:3]
    few = {k: d for k, d in views.detections.items() if k[0] != "cam2" or k in keep}
    with pytest.raises(RigError, match="camera 'cam2': only 3 usable view"):
        calibrate_rig(BOARD, Views(views.cameras, views.frames, views.sizes, few))


def test_print_board_is_detectable_and_true_to_size(tmp_path: Path) -> None:
    png, pdf = tmp_path / "board.png", tmp_path / "board.pdf"
    assert main(["calibrate", "print-board", "-o", str(png), "--dpi", "100", *BOARD_ARGS]) == 0
    img = read_image(png, cv2.IMREAD_GRAYSCALE)
    pps = round(0.1 / 0.0254 * 100)  # pixels a square at about 100 dpi
    assert img.shape == (7 * pps, 9 * pps)  # squares plus one square of margin each side
    from PIL import Image

    dpi = Image.open(png).info["dpi"][0]  # the file says its true size: 100 mm squares
    assert abs(pps / dpi * 25.4 - 100.0) < 0.05
    det = BOARD.detector()(img)
    assert det is not None and len(det.ids) == BOARD.num_corners
    assert main(["calibrate", "print-board", "-o", str(pdf), "--dpi", "100", *BOARD_ARGS]) == 0
    assert pdf.read_bytes()[:4] == b"%PDF"
    assert main(["calibrate", "print-board", "-o", str(tmp_path / "b.txt")]) == 2
    chess = tmp_path / "chess.png"
    assert (
        main(
            [
                "calibrate",
                "print-board",
                "-o",
                str(chess),
                "--dpi",
                "100",
                "--board",
                "chessboard",
                "--squares",
                "9x6",
                "--square-size",
                "0.04",
            ]
        )
        == 0
    )
    det = Board("chessboard", (9, 6), 0.04).detector()(read_image(chess))
    assert det is not None and len(det.ids) == 8 * 5


def test_chessboard_views_numbered_from_either_end(tmp_path: Path) -> None:
    """A chessboard's corners come numbered from either end; the rig must not care."""
    board = Board("chessboard", (8, 6), 0.08)
    rng = np.random.default_rng(5)
    cams = []
    for i, az in enumerate(np.radians([-40, 0, 40])):
        eye = np.array([1.8 * np.sin(az), -1.8 * np.cos(az), 1.6])
        R, t = look_at(eye, [0.0, 0.0, 0.7])
        K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
        cams.append(Camera(f"c{i}", K, np.array([-0.05, 0.01, 0, 0, 0]), R, t, 640, 480))
    sc = board_scene(rng, board, cams, 10)
    det = board.detector()
    found = {}
    for (name, f), img in sc.images.items():
        d = det(img)
        if d is not None:
            if f % 2:  # number every other view from the far end, as OpenCV may
                d.ids = board.num_corners - 1 - d.ids
            found[name, str(f)] = d
    views = Views(
        [c.name for c in cams], [str(f) for f in range(10)], {c.name: (640, 480) for c in cams}, found
    )
    res = calibrate_rig(board, views, intrinsics={c.name: c for c in cams})
    # the world frame's end of a chessboard is the board's choice: compare relative poses
    rot, pos = relative_errors([res.calibration.cameras[c.name] for c in cams], cams)
    assert rot < 0.2 and pos < 0.01, (rot, pos)
    assert all(r.rms_after < 0.5 for r in res.reports)


def test_intrinsics_from_camera_info_yaml(scene: tuple[BoardScene, Path], tmp_path: Path) -> None:
    sc, root = scene
    c = sc.cameras[0]
    info = tmp_path / "cam0.yaml"
    info.write_text(
        yaml.safe_dump(
            {
                "image_width": SIZE[0],
                "image_height": SIZE[1],
                "camera_name": "cam0",
                "camera_matrix": {"rows": 3, "cols": 3, "data": c.K.ravel().tolist()},
                "distortion_model": "plumb_bob",
                "distortion_coefficients": {"rows": 1, "cols": 5, "data": c.dist.tolist()},
            }
        )
    )
    rest = tmp_path / "rest.yaml"
    save_calibration(Calibration({x.name: x for x in sc.cameras[1:]}), rest)
    out = tmp_path / "rig.yaml"
    assert (
        main(
            [
                "calibrate",
                "board",
                "--images",
                str(root),
                "-o",
                str(out),
                "--no-progress",
                "--intrinsics",
                str(info),
                str(rest),
                "--world-frame",
                "0",
                *BOARD_ARGS,
            ]
        )
        == 0
    )
    calib = load_calibration(out)
    for x in sc.cameras:
        assert np.allclose(calib.cameras[x.name].K, x.K)


# --- calibrate people ---------------------------------------------------------------------------


@pytest.mark.parametrize("n_cams", [4, 5])
def test_people_refine_a_bumped_rig(n_cams: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Walkers seen with 3 px noise, 10 % missed joints, 5 % false detections; every camera
    off by 3 deg and 15 cm: back within 0.3 deg and 3 cm (after a similarity alignment)."""
    rng = np.random.default_rng(10 + n_cams)
    true = people_rig(rng, n_cams)
    scene = walkers_scene(rng, true, 50, people=3, noise_px=3.0, miss=0.10, false_rate=0.05)
    bumped = Calibration({c.name: perturbed(rng, c, 3.0, 0.15) for c in true})
    centre0, rot0, _ = similarity_errors(list(bumped.cameras.values()), true)
    assert rot0 > 2.0 and centre0 > 0.05  # the input is really off
    rig, det, out = tmp_path / "rig.yaml", tmp_path / "det.jsonl", tmp_path / "out.yaml"
    save_calibration(bumped, rig)
    det.write_text("\n".join(scene.jsonl_lines()) + "\n")
    assert (
        main(
            [
                "calibrate",
                "people",
                "--cameras",
                str(rig),
                "--detections",
                str(det),
                "-o",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "RMS after" in text and "(held)" in text
    refined = load_calibration(out)
    centre, rot, _ = similarity_errors([refined.cameras[c.name] for c in true], true)
    assert rot < 0.3 and centre < 0.03, (rot, centre)
    c0 = refined.cameras["c0"]  # the held camera (--fix default)
    assert np.allclose(c0.R, bumped.cameras["c0"].R) and np.allclose(c0.t, bumped.cameras["c0"].t)
    for c in true:  # intrinsics are trusted
        assert np.array_equal(refined.cameras[c.name].K, c.K)
    if n_cams == 4:
        # --height: the scale from the people's median standing height
        scaled = tmp_path / "h.yaml"
        h = float(np.median(scene.heights))
        assert (
            main(
                [
                    "calibrate",
                    "people",
                    "--cameras",
                    str(rig),
                    "--detections",
                    str(det),
                    "-o",
                    str(scaled),
                    "--no-progress",
                    "--fix",
                    "c2",
                    "--height",
                    str(h),
                ]
            )
            == 0
        )
        calib = load_calibration(scaled)
        assert np.allclose(calib.cameras["c2"].R, bumped.cameras["c2"].R)
        centre, rot, s = similarity_errors([calib.cameras[c.name] for c in true], true)
        assert rot < 0.3 and centre < 0.03 and abs(s - 1) < 0.03, (rot, centre, s)


def test_people_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(3)
    true = people_rig(rng, 3)
    scene = walkers_scene(rng, true, 3)
    rig, det = tmp_path / "rig.yaml", tmp_path / "det.jsonl"
    save_calibration(Calibration({c.name: c for c in true}), rig)
    det.write_text("\n".join(scene.jsonl_lines()) + "\n")
    base = ["calibrate", "people", "--cameras", str(rig), "--detections", str(det), "--no-progress"]
    assert main([*base, "-o", str(det)]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err
    assert main([*base, "-o", str(tmp_path / "o.yaml"), "--fix", "nope"]) == 2
    assert "--fix nope: not a camera of the rig (c0, c1, c2)" in capsys.readouterr().err
    empty = tmp_path / "empty.jsonl"
    empty.write_text('{"stamp_ns": 0, "views": {"c0": []}}\n')
    assert (
        main(
            [
                "calibrate",
                "people",
                "--cameras",
                str(rig),
                "--detections",
                str(empty),
                "-o",
                str(tmp_path / "o.yaml"),
                "--no-progress",
            ]
        )
        == 2
    )
    assert "no person was seen by two cameras" in capsys.readouterr().err


def test_board_from_a_bag(
    scene: tuple[BoardScene, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--bag: image topics are the cameras, our synchronizer makes the instants (partial sets:
    a camera that did not see the board that instant sent no image)."""
    from light3dpose_ros.bags.msgtypes import COMPRESSED_IMAGE, typestore
    from light3dpose_ros.bags.writer import BagWriter
    from light3dpose_ros.msgs.factory import rosbags_factory
    from light3dpose_ros.msgs.names import camera_topics
    from light3dpose_ros.msgs.sensor import bgr_to_compressed

    sc, _ = scene
    bag = tmp_path / "board.mcap"
    frames = range(0, FRAMES, 2)
    with BagWriter(bag) as w:
        for c in sc.cameras:
            w.add_topic(camera_topics(c.name, True)[0], COMPRESSED_IMAGE)
        for f in frames:
            for c in sc.cameras:
                if (c.name, f) in sc.images:
                    stamp = 10**9 + f * 200_000_000 + int(c.name[-1]) * 3_000_000  # 3 ms apart
                    bgr = cv2.cvtColor(sc.images[c.name, f], cv2.COLOR_GRAY2BGR)
                    w.write_msg(
                        camera_topics(c.name, True)[0],
                        stamp,
                        bgr_to_compressed(rosbags_factory(typestore()), bgr, stamp, c.name, "jpeg", 97),
                    )
    given = tmp_path / "intrinsics.yaml"
    save_calibration(Calibration({c.name: c for c in sc.cameras}), given)
    out = tmp_path / "rig.yaml"
    assert (
        main(
            [
                "calibrate",
                "board",
                "--bag",
                str(bag),
                "-o",
                str(out),
                "--no-progress",
                "--intrinsics",
                str(given),
                "--world-frame",
                "0",
                *BOARD_ARGS,
            ]
        )
        == 0
    )
    assert "cam3" in capsys.readouterr().out
    calib = load_calibration(out)
    assert calib.image_topics["cam0"] == camera_topics("cam0", True)[0]
    rot, pos = relative_errors([calib.cameras[c.name] for c in sc.cameras], sc.cameras)
    assert rot < 0.2 and pos < 0.01, (rot, pos)
    for c in sc.cameras:  # set 0 = frame 0, the board on the floor: the world frame
        assert np.linalg.norm(calib.cameras[c.name].center - c.center) < 0.01
