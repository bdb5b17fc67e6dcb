"""Hostile input at the command line: no command destroys its input or leaves a half-written
output, and every error is one line with rc != 0 (rc 2 for bad input), never a traceback."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest
import yaml
from conftest import DEMO

from light3dpose_ros.cli import main

CAM = {
    "width": 640,
    "height": 480,
    "K": [500, 0, 320, 0, 500, 240, 0, 0, 1],
    "R": [1, 0, 0, 0, 1, 0, 0, 0, 1],
    "t": [0, 0, 3],
}


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_line_error(capsys, *names: str) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    for n in names:
        assert n in err, err
    return err


@pytest.fixture()
def calib(tmp_path: Path) -> Path:
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump({"cameras": {"c1": CAM, "c2": {**CAM, "t": [1, 0, 3]}}}))
    return path


def test_replay_onto_its_input_refuses_and_leaves_it_byte_identical(tmp_path, calib, capsys):
    bag = tmp_path / "bag.mcap"
    bag.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 40)
    before = _digest(bag)
    assert main(["replay", str(bag), "-o", str(bag), "--calibration", str(calib)]) == 2
    _one_line_error(capsys, "refusing to overwrite", str(bag))
    assert _digest(bag) == before


def test_lift_onto_its_input_refuses_and_leaves_it_byte_identical(tmp_path, calib, capsys):
    src = tmp_path / "v.jsonl"
    src.write_text(json.dumps({"stamp_ns": 1, "views": {"c1": []}}) + "\n")
    before = _digest(src)
    rc = main(["lift", "--cameras", str(calib), "--detections", str(src), "--output", str(src)])
    assert rc == 2
    _one_line_error(capsys, "refusing to overwrite")
    assert _digest(src) == before


def test_convert_calib_onto_its_input_refuses(tmp_path, calib, capsys):
    before = _digest(calib)
    assert main(["convert-calib", str(calib), "-o", str(calib)]) == 2
    _one_line_error(capsys, "refusing to overwrite")
    assert _digest(calib) == before


@pytest.mark.parametrize("command", ["replay", "play"])
def test_magic_only_mcap_is_one_line_rc_2(tmp_path, calib, capsys, command):
    bag = tmp_path / "magic.mcap"
    bag.write_bytes(b"\x89MCAP0\r\n")
    args = (
        [command, str(bag), "-o", str(tmp_path / "out.mcap"), "--calibration", str(calib)]
        if command == "replay"
        else [command, str(bag)]
    )
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "damaged bag" in err and str(bag) in err
    assert not (tmp_path / "out.mcap").exists()


def test_space_too_large_for_any_grid_is_refused(tmp_path, capsys):
    path = tmp_path / "rig.yaml"
    path.write_text(
        yaml.safe_dump({"cameras": {"c1": CAM}, "space": {"center": [0, 0, 1], "size": [1e6, 1e6, 1e6]}})
    )
    bag = tmp_path / "bag.mcap"
    bag.write_bytes(b"\x89MCAP0\r\n")
    src = tmp_path / "v.jsonl"
    src.write_text("")
    rc = main(
        ["lift", "--cameras", str(path), "--detections", str(src), "--output", str(tmp_path / "o.jsonl")]
    )
    assert rc == 2
    _one_line_error(capsys, "space size")
    assert not (tmp_path / "o.jsonl").exists()


@pytest.mark.parametrize(
    "option, value", [("--space-size", "nan"), ("--space-center", "nan"), ("--space-size", "-1")]
)
def test_lift_space_options_must_be_finite(tmp_path, calib, capsys, option, value):
    src = tmp_path / "v.jsonl"
    src.write_text("")
    rc = main(
        [
            "lift",
            "--cameras",
            str(calib),
            "--detections",
            str(src),
            "--output",
            str(tmp_path / "o.jsonl"),
            option,
            value,
            "1",
            "1",
        ]
    )
    assert rc == 2
    _one_line_error(capsys, option)


@pytest.mark.skipif(not DEMO.is_dir(), reason="demo images not found")
@pytest.mark.parametrize("option", ["--rate", "--scale"])
def test_make_bag_bad_number_leaves_no_bag(tmp_path, capsys, option):
    out = tmp_path / "out.mcap"
    assert main(["make-bag", "--images", str(DEMO), "-o", str(out), "--frames", "1", option, "nan"]) == 2
    _one_line_error(capsys, option)
    assert list(tmp_path.iterdir()) == []


def test_unexpected_error_is_one_line_and_debug_shows_the_traceback(calib, capsys, monkeypatch):
    import light3dpose_ros.tools.convert_calib as tool

    def broken(args):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(tool, "run", broken)
    assert main(["convert-calib", str(calib), "-o", "x.yaml"]) == 1
    _one_line_error(capsys, "ZeroDivisionError: a bug", "--debug")
    with pytest.raises(ZeroDivisionError):
        main(["convert-calib", str(calib), "-o", "x.yaml", "--debug"])
    monkeypatch.setenv("LIGHT3DPOSE_DEBUG", "1")
    with pytest.raises(ZeroDivisionError):
        main(["convert-calib", str(calib), "-o", "x.yaml"])


@pytest.mark.skipif(not DEMO.is_dir(), reason="demo images not found")
def test_make_bag_failing_half_way_leaves_no_bag(tmp_path, capsys):
    """The second camera's image is unreadable: rc 2, one line, no bag, no temporary left."""
    import shutil

    images = tmp_path / "images"
    for cam in ("00_03", "00_06"):
        (images / cam).mkdir(parents=True)
        first = sorted((DEMO / cam).glob("*.jpg"))[0]
        shutil.copy(first, images / cam / first.name)
    bad = next((images / "00_06").glob("*.jpg"))
    bad.write_bytes(b"not a jpeg")
    out = tmp_path / "out.mcap"
    assert (
        main(
            [
                "make-bag",
                "--images",
                str(images),
                "--calibration",
                str(DEMO / "camera_parameters.json"),
                "-o",
                str(out),
                "--scale",
                "0.1",
            ]
        )
        == 2
    )
    _one_line_error(capsys, str(bad), "not a readable image")
    assert not out.exists() and not list(tmp_path.glob(".*partial"))


def _digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): _digest(p) for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.skipif(not DEMO.is_dir(), reason="demo images not found")
def test_replay_into_the_bags_own_files_refuses_every_alias(tmp_path, capsys):
    """`replay BAG -o BAG/<its .mcap>` must not replace the recording: the file itself, a
    `..` path to it, a symlink and a hard link to it, a new file inside the bag directory and
    the calibration are all refused with rc 2 and every file of the bag stays byte-identical."""
    import os

    from light3dpose_ros.bags.make_bag import BagOptions, make_bag
    from light3dpose_ros.calib.load import load_calibration
    from light3dpose_ros.calib.ours import save_calibration

    bag = tmp_path / "bag"
    calib, _ = make_bag(
        DEMO,
        bag,
        load_calibration(DEMO / "camera_parameters.json"),
        ["00_03", "00_06"],
        BagOptions(scale=0.1, max_frames=1),
    )
    save_calibration(calib, tmp_path / "rig.yaml")
    (mcap,) = bag.glob("*.mcap")
    os.symlink(mcap, tmp_path / "link.mcap")
    os.link(mcap, tmp_path / "hard.mcap")
    before = _digests(tmp_path)
    aliases = [
        mcap,
        bag / ".." / "bag" / mcap.name,
        tmp_path / "link.mcap",
        tmp_path / "hard.mcap",
        bag / "results.mcap",
    ]
    for out in aliases:
        rc = main(["replay", str(bag), "-o", str(out), "--calibration", str(tmp_path / "rig.yaml")])
        assert rc == 2, out
        _one_line_error(capsys, "refusing", str(out))
    rc = main(
        [
            "replay",
            str(bag),
            "-o",
            str(tmp_path / "x.mcap"),
            "--png",
            str(tmp_path / "rig.yaml"),
            "--calibration",
            str(tmp_path / "rig.yaml"),
        ]
    )
    assert rc == 2
    _one_line_error(capsys, "refusing to overwrite")
    assert _digests(tmp_path) == before
    assert not (bag / "results.mcap").exists() and not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize("command", ["lift", "detect2d", "eval", "train"])
def test_other_commands_refuse_an_output_linked_to_an_input(tmp_path, calib, capsys, command):
    """A symlink to an input as the output of lift (detections), detect2d (an image), eval
    (--replot's JSON) and train (--init as OUT/last.pt) is refused, the input left as it was."""
    import os

    src = tmp_path / "input.bin"
    src.write_bytes(b"{}\n")
    os.symlink(src, tmp_path / "alias")
    argv = {
        "lift": [
            "lift",
            "--cameras",
            str(calib),
            "--detections",
            str(src),
            "--output",
            str(tmp_path / "alias"),
        ],
        "detect2d": ["detect2d", str(src), "-o", str(tmp_path / "alias")],
        "eval": ["eval", "--replot", str(src), "--plot", str(tmp_path / "alias")],
        "train": ["train", "--init", str(src), "--out", str(tmp_path)],
    }[command]
    if command == "train":
        os.replace(tmp_path / "alias", tmp_path / "last.pt")
    before = _digest(src)
    assert main(argv) == 2
    _one_line_error(capsys, "refusing")
    assert _digest(src) == before


def _cli(*args: str) -> list[str]:
    import sys

    return [sys.executable, "-m", "light3dpose_ros.cli", *args]


def _env() -> dict[str, str]:
    import os

    return dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))


def _wait_for(predicate, proc, seconds: float = 120.0) -> None:
    import time

    end = time.time() + seconds
    while time.time() < end and proc.poll() is None and not predicate():
        time.sleep(0.05)
    assert proc.poll() is None, "the command ended before the signal"
    assert predicate(), "timed out"


@pytest.mark.parametrize(
    ("signame", "rc", "said"),
    [("SIGINT", 130, "interrupted (Ctrl-C)"), ("SIGTERM", 143, "terminated (SIGTERM)")],
)
def test_a_signal_in_lift_keeps_every_finished_line_and_prints_the_summary(
    tmp_path, calib, signame, rc, said
):
    """Ctrl-C, and SIGTERM (timeout, systemd, docker) as Ctrl-C: its rc, one line saying so
    with the closing summary, the output renamed into place with its finished lines, no
    temporary."""
    import signal
    import subprocess

    from light3dpose_ros.model.volumetric import VolumetricConfig, VolumetricNet, save_checkpoint

    save_checkpoint(tmp_path / "identity.pt", VolumetricNet(VolumetricConfig()))
    person = {"layout": "cmu14", "keypoints": [[300.0 + j, 100.0 + 20 * j, 0.9] for j in range(14)]}
    out = tmp_path / "out.jsonl"
    proc = subprocess.Popen(
        _cli(
            "lift",
            "--cameras",
            str(calib),
            "--detections",
            "-",
            "--output",
            str(out),
            "--model",
            str(tmp_path / "identity.pt"),
            "--precision",
            "fp32",
            "--no-track",
        ),
        stdin=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        # a test run started in the background inherits SIGINT ignored (POSIX shells do that
        # for `&`); lift must meet Ctrl-C as in a terminal
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert proc.stdin is not None
    for k in range(3):  # the input stays open: lift waits for more when the signal comes
        proc.stdin.write(json.dumps({"stamp_ns": k, "views": {"c1": [person], "c2": [person]}}) + "\n")
    proc.stdin.flush()

    def three_done() -> bool:
        partial = list(tmp_path.glob(".out.jsonl.*.partial/out.jsonl"))
        return bool(partial) and partial[0].read_text().count("\n") >= 3

    _wait_for(three_done, proc)
    proc.send_signal(getattr(signal, signame))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == rc, err
    assert "Traceback" not in err
    assert "lift: wrote 3 line(s)" in err and said in err
    assert [json.loads(x)["stamp_ns"] for x in out.read_text().splitlines()] == [0, 1, 2]
    assert not list(tmp_path.glob(".*partial*"))


@pytest.mark.skipif(not DEMO.is_dir(), reason="demo images not found")
def test_sigterm_in_replay_is_one_line_rc_143_and_leaves_no_temporary(tmp_path):
    """SIGTERM while replay writes: rc 143, one line saying so, no `.NAME.*.partial` file or
    directory left beside the output."""
    import signal
    import subprocess

    from light3dpose_ros.bags.make_bag import BagOptions, make_bag
    from light3dpose_ros.calib.load import load_calibration
    from light3dpose_ros.calib.ours import save_calibration
    from light3dpose_ros.model.volumetric import VolumetricConfig, VolumetricNet, save_checkpoint

    images = tmp_path / "images"  # 40 frames of 2 cameras: replay runs for a while
    for cam in ("00_03", "00_06"):
        (images / cam).mkdir(parents=True)
        frames = sorted((DEMO / cam).glob("*.jpg"))
        for k in range(40):
            os.symlink(frames[k % len(frames)], images / cam / f"{k:03d}.jpg")
    calib, _ = make_bag(
        images,
        tmp_path / "bag",
        load_calibration(DEMO / "camera_parameters.json"),
        ["00_03", "00_06"],
        BagOptions(scale=0.1),
    )
    save_calibration(calib, tmp_path / "rig.yaml")
    save_checkpoint(tmp_path / "identity.pt", VolumetricNet(VolumetricConfig()))
    out = tmp_path / "out.mcap"
    proc = subprocess.Popen(
        _cli(
            "replay",
            str(tmp_path / "bag"),
            "-o",
            str(out),
            "--calibration",
            str(tmp_path / "rig.yaml"),
            "--model",
            str(tmp_path / "identity.pt"),
            "--no-progress",
            "--no-track",
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    _wait_for(lambda: bool(list(tmp_path.glob(".out.mcap.*.partial*"))), proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    assert err.splitlines()[-1] == "light3dpose replay: terminated (SIGTERM)"
    assert not list(tmp_path.glob(".*partial*"))


def _panoptic(**override) -> dict:
    cam = {
        "name": "00_01",
        "K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]],
        "distCoef": [0, 0, 0, 0, 0],
        "R": [[1, 0, 0], [0, 0, -1], [0, 1, 0]],
        "t": [[0], [0], [300]],
        "resolution": [640, 480],
    }
    return {**cam, **override}


def _ours(**override) -> dict:
    return {"cameras": {"c1": {**CAM, **override}, "c2": {**CAM, "t": [1, 0, 3]}}}


_TOML_TABLE = (
    "size = [640, 480]\nmatrix = [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\n"
    "distortions = [0, 0, 0, 0]\nrotation = [0, 0, 0]\ntranslation = [0, 0, 3]\n"
)
_R = "R: [1,0,0,0,1,0,0,0,1], t: [0, 0, 0]"
_K = "K: [500,0,320,0,500,240,0,0,1]"


@pytest.mark.parametrize(
    "name, data, words",
    [
        # text that does not parse, or parses to no camera
        ("syntax.yaml", "cameras:\n  c1: [\n", ["not valid YAML"]),
        ("empty.yaml", "cameras: {}\n", ["no cameras"]),
        ("dupkey.yaml", "cameras:\n  c1: {}\n  c1: {}\n", ["duplicate key 'c1'"]),
        ("dupkey.json", b'{"cameras": {}, "cameras": {"c1": {}}}', ["duplicate key 'cameras'"]),
        ("utf8.json", b'{"cameras": {"c1": \xff}}', ["not UTF-8"]),
        ("empty.json", b"", ["not valid JSON"]),
        # a key missing, unknown, or of the wrong kind
        (
            "noK.yaml",
            {"cameras": {"c1": {k: v for k, v in CAM.items() if k != "K"}}},
            ["camera 'c1'", "missing key 'K'"],
        ),
        (
            "K3.yaml",
            f"cameras:\n  c1: {{width: 640, height: 480, K: [1, 0, 0], {_R}}}\n",
            ["camera 'c1'", "key 'K'", "expected a list of 9 numbers"],
        ),
        (
            "Kstr.yaml",
            f"cameras:\n  c1: {{width: 640, height: 480, K: ['500',0,320,0,500,240,0,0,1], {_R}}}\n",
            ["camera 'c1'", "key 'K'"],
        ),
        (
            "wstr.yaml",
            f"cameras:\n  c1: {{width: '640', height: 480, {_K}, {_R}}}\n",
            ["camera 'c1'", "width"],
        ),
        ("focal.yaml", _ours(focal=3), ["camera 'c1'", "unknown key(s) ['focal']"]),
        (
            "dup.json",
            {"cameras": [_panoptic(), _panoptic(), _panoptic(name="00_02")]},
            ["camera '00_01'", "key 'name'", "second camera of that name"],
        ),
        (
            "Calib.toml",
            f'[cam_1]\nname = "a"\n{_TOML_TABLE}\n[cam_2]\nname = "a"\n{_TOML_TABLE}',
            ["camera 'a'", "key 'name'"],
        ),
        # values that parse but no camera has
        (
            "huge.yaml",
            f"cameras:\n  c1: {{width: 640, height: 480, K: [{10**400},0,320,0,500,240,0,0,1], {_R}}}\n",
            ["float64"],
        ),
        (
            "tiny.yaml",
            f"cameras:\n  c1: {{width: 640, height: 480, K: [1.0e-300,0,320,0,500,240,0,0,1], {_R}}}\n",
            ["camera 'c1'", "singular"],
        ),
        ("nan.yaml", _ours(t=[0, float("nan"), 3]), ["camera 'c1'", "t: non-finite value"]),
        ("R.yaml", _ours(R=[1, 0, 0, 0, 2, 0, 0, 0, 1]), ["camera 'c1'", "R is not a rotation"]),
        ("w0.yaml", _ours(width=0), ["camera 'c1'", "width must be a positive integer"]),
        ("far.yaml", _ours(t=[0, 0, 1e308]), ["camera 'c1'", "key 't'", "from the world origin"]),
        ("far.json", {"cameras": [_panoptic(t=[[0], [0], [1e308]])]}, ["camera '00_01'", "key 't'"]),
        ("k1.yaml", _ours(dist=[1e308, 0, 0, 0, 0]), ["camera 'c1'", "key 'dist'", "k1 = 1e+308"]),
        ("p2.yaml", _ours(dist=[0, 0, 0, 5, 0]), ["camera 'c1'", "key 'dist'", "p2 = 5"]),
        ("width.yaml", _ours(width=10**12), ["camera 'c1'", "key 'width'", "1..100000"]),
        ("res.json", {"cameras": [_panoptic(resolution=[640, 10**12])]}, ["camera '00_01'", "key 'height'"]),
        ("fx.yaml", _ours(K=[1e9, 0, 320, 0, 500, 240, 0, 0, 1]), ["camera 'c1'", "key 'K'", "fx"]),
        ("cx.yaml", _ours(K=[500, 0, 1e6, 0, 500, 240, 0, 0, 1]), ["camera 'c1'", "key 'K'", "cx"]),
        ("skew.yaml", _ours(K=[500, 1e5, 320, 0, 500, 240, 0, 0, 1]), ["camera 'c1'", "skew"]),
    ],
)
def test_a_bad_calibration_is_one_line_naming_file_camera_and_key(tmp_path, capsys, name, data, words):
    """A calibration file that does not parse, lacks a key, or holds values no real camera has
    (a camera 1e306 m away, k1 = 1e308, a width of 10**12 px, a camera name given twice): rc 2
    and one line naming the file, the camera and the key, in every format and every command."""
    path = tmp_path / name
    if isinstance(data, dict):
        data = json.dumps(data) if name.endswith(".json") else yaml.safe_dump(data)
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    assert main(["convert-calib", str(path), "-o", str(tmp_path / "out.yaml")]) == 2
    _one_line_error(capsys, str(path), *words)
    assert not (tmp_path / "out.yaml").exists()
    assert (
        main(
            [
                "lift",
                "--cameras",
                str(path),
                "--detections",
                str(tmp_path / "x.jsonl"),
                "--output",
                str(tmp_path / "o.jsonl"),
            ]
        )
        == 2
    )
    _one_line_error(capsys, str(path), *words)


def test_camera_info_with_an_absurd_width_is_refused() -> None:
    """The same bounds hold for a live CameraInfo (it builds its Camera the same way)."""
    import numpy as np

    from light3dpose_ros.bags.msgtypes import typestore
    from light3dpose_ros.geometry import Camera
    from light3dpose_ros.msgs.sensor import ConvertError, camera_from_info

    T = typestore().types
    msg = T["sensor_msgs/msg/CameraInfo"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""
        ),
        height=480,
        width=10**12,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=np.array([500.0, 0, 320, 0, 500, 240, 0, 0, 1]),
        r=np.eye(3).ravel(),
        p=np.zeros(12),
        binning_x=0,
        binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )
    file_cam = Camera(
        "c1", np.array(CAM["K"], float).reshape(3, 3), np.zeros(5), np.eye(3), np.array([0, 0, 3.0]), 640, 480
    )
    with pytest.raises(ConvertError, match="image size 1000000000000x480"):
        camera_from_info(msg, file_cam)


@pytest.fixture()
def pickled_object(tmp_path: Path) -> Path:
    """A torch file whose loading would build an arbitrary Python object (run code)."""
    import argparse

    import torch

    path = tmp_path / "evil.pt"
    torch.save({"format": "light3dpose.volumetric/1", "payload": argparse.Namespace(x=1)}, path)
    return path


def test_a_refused_checkpoint_is_one_line_without_torchs_advice(tmp_path, calib, capsys, pickled_object):
    """Not 7 lines of torch text advising weights_only=False: one line, rc 2, for the
    volumetric model (lift) and the Lightweight OpenPose weights (detect2d)."""
    import cv2
    import numpy as np

    (tmp_path / "v.jsonl").write_text("")
    assert (
        main(
            [
                "lift",
                "--cameras",
                str(calib),
                "--detections",
                str(tmp_path / "v.jsonl"),
                "--output",
                str(tmp_path / "o.jsonl"),
                "--model",
                str(pickled_object),
            ]
        )
        == 2
    )
    err = _one_line_error(capsys, str(pickled_object), "not a plain weights file", "refused for safety")
    assert "weights_only" not in err
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((16, 16, 3), np.uint8))
    assert (
        main(
            [
                "detect2d",
                str(tmp_path / "a.png"),
                "-o",
                str(tmp_path / "o.png"),
                "--backbone",
                "lightweight_openpose",
                "--weights",
                str(pickled_object),
            ]
        )
        == 2
    )
    err = _one_line_error(capsys, "refused for safety")
    assert "weights_only" not in err
    assert (
        main(
            [
                "detect2d",
                str(tmp_path / "a.png"),
                "-o",
                str(tmp_path / "o.png"),
                "--backbone",
                "lightweight_openpose",
            ]
        )
        == 2
    )  # no weights given
    _one_line_error(capsys, "views2d.weights")


@pytest.mark.parametrize("command", ["export", "lift", "replay"])
def test_a_config_nested_100k_deep_names_the_file(tmp_path, calib, capsys, command):
    deep = tmp_path / "deep.yaml"
    deep.write_text("a: " + "[" * 100_000 + "]" * 100_000 + "\n")
    argv = {
        "export": ["export", "-o", str(tmp_path / "onnx")],
        "lift": [
            "lift",
            "--cameras",
            str(calib),
            "--detections",
            str(calib),
            "--output",
            str(tmp_path / "o.jsonl"),
        ],
        "replay": [
            "replay",
            str(tmp_path / "bag.mcap"),
            "-o",
            str(tmp_path / "o.mcap"),
            "--calibration",
            str(calib),
        ],
    }[command]
    assert main([*argv, "--config", str(deep)]) == 2
    _one_line_error(capsys, str(deep), "nested too deeply")


def test_export_refuses_to_write_over_its_model(tmp_path, capsys):
    """export's file names come from the networks: a --model saved under the name the
    volumetric ONNX would get in -o is refused before anything is written."""
    from light3dpose_ros.model.tfpose_weights import converted_path
    from light3dpose_ros.model.volumetric import VolumetricConfig, VolumetricNet, save_checkpoint

    if not converted_path().exists():
        pytest.skip("converted 2D weights not found (light3dpose setup-weights)")
    model = tmp_path / "volumetric_v2v32_32x32x16.onnx"
    save_checkpoint(model, VolumetricNet(VolumetricConfig()))
    before = _digest(model)
    assert main(["export", "-o", str(tmp_path), "--model", str(model)]) == 2
    _one_line_error(capsys, "refusing to overwrite", str(model))
    assert _digest(model) == before and sorted(tmp_path.iterdir()) == [model]
