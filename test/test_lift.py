"""`light3dpose lift`: JSONL detections of any 2D detector -> 3D people; malformed lines skipped."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from light3dpose_ros.calib.ours import save_calibration
from light3dpose_ros.calib.rig import Calibration, Space
from light3dpose_ros.cli import main
from light3dpose_ros.geometry import Camera, look_at
from light3dpose_ros.model.volumetric import VolumetricConfig, VolumetricNet, save_checkpoint
from light3dpose_ros.synth.poses import place, sample_pose

COCO18_FROM_CMU14 = (1, 0, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13)  # coco18 index of CMU14 j


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lift")
    cams = {}
    for i, az in enumerate(np.radians([20, 110, 200, 290])):
        eye = (4.5 * np.cos(az), 4.5 * np.sin(az), 2.5)
        R, t = look_at(eye, (0.0, 0.0, 1.0))
        K = np.array([[900.0, 0, 640], [0, 900.0, 360], [0, 0, 1]])
        cams[f"c{i}"] = Camera(f"c{i}", K, np.zeros(5), R, t, 1280, 720)
    save_calibration(Calibration(cams, Space((0.0, 0.0, 1.2), (4.8, 4.8, 2.4))), tmp / "cams.yaml")
    # The untrained identity-start model: its output is the mean-over-views vote of the maps.
    save_checkpoint(tmp / "identity.pt", VolumetricNet(VolumetricConfig()))
    pose = place(sample_pose(np.random.default_rng(7), "standing", 1.75), (0.3, -0.2), 0.4)
    return tmp, cams, pose


FAST = ("--precision", "fp32", "--no-track")


def _files(tmp_path: Path) -> tuple[str, str]:
    """(detections, output) in tmp_path."""
    return str(tmp_path / "in.jsonl"), str(tmp_path / "out.jsonl")


def _views(cams, pose, layout):
    views = {}
    for name, cam in cams.items():
        uv, _ = cam.project(pose)
        if layout == "cmu14":
            kp = [[float(x), float(y), 0.9] for x, y in uv]
        else:  # coco18: 18 joints, eyes/ears missing (score 0)
            kp = [[0.0, 0.0, 0.0]] * 18
            for j, (x, y) in enumerate(uv):
                kp[COCO18_FROM_CMU14[j]] = [float(x), float(y), 0.8]
        views[name] = [{"layout": layout, "keypoints": kp}]
    return views


def test_lift_skips_malformed_lines_by_number_and_lifts_the_good_ones(setup, capsys) -> None:
    tmp, cams, pose = setup
    lines = [
        json.dumps({"stamp_ns": 100, "views": _views(cams, pose, "cmu14")}),
        "{not json",
        json.dumps({"stamp_ns": 200, "views": {"nope": []}}),
        json.dumps({"stamp_ns": 300, "views": {"c0": [{"layout": "coco18", "keypoints": [[1, 2, 3]]}]}}),
        json.dumps({"stamp_ns": 400, "views": _views(cams, pose, "coco18")}),
        json.dumps({"stamp_ns": 500, "views": {n: [] for n in cams}}),
        json.dumps({"stamp_ns": "x", "views": {}}),
    ]
    (tmp / "in.jsonl").write_text("\n".join(lines) + "\n")
    rc = main(
        [
            "lift",
            "--cameras",
            str(tmp / "cams.yaml"),
            "--detections",
            str(tmp / "in.jsonl"),
            "--output",
            str(tmp / "out.jsonl"),
            "--model",
            str(tmp / "identity.pt"),
            "--precision",
            "fp32",
            "--no-track",
        ]
    )
    assert rc == 0
    err = capsys.readouterr().err
    for n, what in (
        (2, "not valid JSON"),
        (3, "'nope' is not in the calibration"),
        (4, "expected 18 [x, y, score]"),
        (7, "stamp_ns"),
    ):
        assert f"in.jsonl:{n}: " in err and what in err
    assert "4 malformed line(s) skipped: 2, 3, 4, 7" in err
    out = [json.loads(x) for x in (tmp / "out.jsonl").read_text().splitlines()]
    assert [o["stamp_ns"] for o in out] == [100, 400, 500]
    assert out[2]["people"] == []
    for o in out[:2]:
        assert len(o["people"]) == 1
        person = o["people"][0]
        assert len(person["joints"]) == 14 and person["id"] == 0
        found = np.array([j[:3] for j in person["joints"] if j is not None])
        gt = np.array([p for p, j in zip(pose, person["joints"]) if j is not None])
        assert len(found) >= 8
        assert np.linalg.norm(found - gt, axis=1).mean() < 0.1


def test_lift_reports_a_missing_detections_file(setup, capsys) -> None:
    tmp, _, _ = setup
    rc = main(
        [
            "lift",
            "--cameras",
            str(tmp / "cams.yaml"),
            "--detections",
            str(tmp / "no.jsonl"),
            "--output",
            str(tmp / "o.jsonl"),
            "--model",
            str(tmp / "identity.pt"),
        ]
    )
    assert rc == 2 and "detections file not found" in capsys.readouterr().err


def test_lift_tracks_walkers_with_stable_ids(setup, capsys) -> None:
    """Two people walking past each other for 0.8 s at 10 Hz: from the tracker's birth on, every
    line has both, each walker keeps one id, the ids differ; --config is the replay config."""
    from light3dpose_ros.synth.walkers import Walker

    tmp, cams, _ = setup
    walkers = [
        Walker([(-1.2, -0.5), (1.2, -0.5)], 1.3, 1.80),
        Walker([(1.2, 0.6), (-1.2, 0.6)], 1.1, 1.65, phase0=1.0),
    ]
    frames = 8
    lines = []
    for f in range(frames):
        t = 0.1 * f
        views = {}
        for name, cam in cams.items():
            views[name] = [
                {
                    "layout": "cmu14",
                    "keypoints": [[float(x), float(y), 0.9] for x, y in cam.project(w.joints(t))[0]],
                }
                for w in walkers
            ]
        lines.append(json.dumps({"stamp_ns": 1_000_000_000 + 100_000_000 * f, "views": views}))
    (tmp / "walk.jsonl").write_text("\n".join(lines) + "\n")
    (tmp / "cfg.yaml").write_text("estimator:\n  tracker: {birth_frames: 2}\n  decode: {min_score: 0.0}\n")
    rc = main(
        [
            "lift",
            "--cameras",
            str(tmp / "cams.yaml"),
            "--detections",
            str(tmp / "walk.jsonl"),
            "--output",
            str(tmp / "walk_out.jsonl"),
            "--model",
            str(tmp / "identity.pt"),
            "--precision",
            "fp32",
            "--config",
            str(tmp / "cfg.yaml"),
        ]
    )
    assert rc == 0
    assert "tracker on" in capsys.readouterr().err
    out = [json.loads(x) for x in (tmp / "walk_out.jsonl").read_text().splitlines()]
    assert len(out) == frames and out[0]["people"] == []  # tentative on its first frame
    ids: dict[int, set[int]] = {0: set(), 1: set()}
    for f, o in enumerate(out[1:], start=1):
        assert len(o["people"]) == 2
        for person in o["people"]:
            found = np.array([j[:3] if j is not None else [np.nan] * 3 for j in person["joints"]])
            err = [np.nanmean(np.linalg.norm(found - w.joints(0.1 * f), axis=1)) for w in walkers]
            k = int(np.argmin(err))
            assert err[k] < 0.15
            ids[k].add(person["id"])
    assert all(len(v) == 1 for v in ids.values()) and ids[0] != ids[1]


def test_lift_reports_a_bad_config(setup, capsys) -> None:
    tmp, _, _ = setup
    (tmp / "bad.yaml").write_text("estimator:\n  tracker: {gate: fast}\n")
    (tmp / "one.jsonl").write_text("")
    rc = main(
        [
            "lift",
            "--cameras",
            str(tmp / "cams.yaml"),
            "--detections",
            str(tmp / "one.jsonl"),
            "--output",
            str(tmp / "o.jsonl"),
            "--config",
            str(tmp / "bad.yaml"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "bad.yaml" in err and "gate" in err


@pytest.mark.parametrize("copies", [10, 100])
def test_identical_copies_of_a_person_render_as_one(copies):
    """Overlapping limbs average: N identical detections give the maps of one."""
    from light3dpose_ros.geometry import Camera
    from light3dpose_ros.tools.lift import render_detections

    cam = Camera(
        "c",
        np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]),
        np.zeros(5),
        np.eye(3),
        np.array([0.0, 0, 3]),
        640,
        480,
    )
    kp = np.stack([np.linspace(200, 400, 14), np.linspace(100, 400, 14), np.ones(14)], axis=1)
    one = render_detections(cam, [kp])
    many = render_detections(cam, [kp] * copies)
    np.testing.assert_allclose(many[0], one[0])
    np.testing.assert_allclose(many[1], one[1], atol=1e-5)
    assert np.abs(one[1]).max() > 0.1


def test_lift_counts_one_person_however_often_a_view_repeats_it(setup, capsys) -> None:
    """A detector that repeats one person 1, 10 or 100 times in a view: one person each."""
    tmp, cams, pose = setup
    lines = []
    for k, copies in enumerate((1, 10, 100)):
        views = _views(cams, pose, "cmu14")
        views["c0"] = views["c0"] * copies
        lines.append(json.dumps({"stamp_ns": k, "views": views}))
    (tmp / "copies.jsonl").write_text("\n".join(lines) + "\n")
    rc = main(
        [
            "lift",
            "--cameras",
            str(tmp / "cams.yaml"),
            "--detections",
            str(tmp / "copies.jsonl"),
            "--output",
            str(tmp / "copies_out.jsonl"),
            "--no-track",
            "--max-people",
            "100",
        ]
    )
    assert rc == 0
    out = [json.loads(x) for x in (tmp / "copies_out.jsonl").read_text().splitlines()]
    assert [len(o["people"]) for o in out] == [1, 1, 1]
    scores = [o["people"][0]["score"] for o in out]
    assert max(scores) - min(scores) < 1e-3


def lift_args(tmp: Path, detections: str, output: str, *extra: str) -> list[str]:
    """`lift` arguments on the fixture's rig and identity model."""
    return [
        "lift",
        *("--cameras", str(tmp / "cams.yaml"), "--model", str(tmp / "identity.pt")),
        *("--detections", detections, "--output", output, *extra),
    ]


def _lift_cmd(tmp: Path, detections: str, output: str) -> list[str]:
    import sys

    return [sys.executable, "-m", "light3dpose_ros.cli", *lift_args(tmp, detections, output, *FAST)]


def _env() -> dict[str, str]:
    import os
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[1])
    return dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _lift_stream(tmp: Path) -> subprocess.Popen[str]:
    """lift in a child process, stdin -> stdout, every pipe open as text."""
    return subprocess.Popen(
        _lift_cmd(tmp, "-", "-"),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )


def test_lift_streams_stdin_to_stdout_line_by_line(setup) -> None:
    """`--detections - --output -`: each result line comes out while the input is still open
    (a detector upstream keeps running), and the closing summary goes to stderr."""

    tmp, cams, pose = setup
    proc = _lift_stream(tmp)
    try:
        assert proc.stdin is not None and proc.stdout is not None
        for k in range(2):
            proc.stdin.write(json.dumps({"stamp_ns": k, "views": _views(cams, pose, "cmu14")}) + "\n")
            proc.stdin.flush()
            got = json.loads(proc.stdout.readline())  # before stdin is closed
            assert got["stamp_ns"] == k and len(got["people"]) == 1
        proc.stdin.close()
        assert proc.wait(timeout=60) == 0
        assert "wrote 2 line(s) to stdout" in proc.stderr.read()  # type: ignore[union-attr]
    finally:
        proc.kill()
        proc.wait()


def test_lift_reads_a_fifo(setup, tmp_path, capsys) -> None:
    """A FIFO (a detector writing into a named pipe) is read, not "not found"."""
    import os
    import threading

    tmp, cams, pose = setup
    fifo = tmp_path / "det.fifo"
    os.mkfifo(fifo)
    line = json.dumps({"stamp_ns": 5, "views": _views(cams, pose, "cmu14")}) + "\n"
    writer = threading.Thread(target=lambda: fifo.write_text(line * 2))
    writer.start()
    rc = main(lift_args(tmp, str(fifo), str(tmp_path / "out.jsonl"), *FAST))
    writer.join(timeout=30)
    assert rc == 0, capsys.readouterr().err
    assert len((tmp_path / "out.jsonl").read_text().splitlines()) == 2


def test_lift_counts_ignored_joints_by_kind(setup, tmp_path, capsys) -> None:
    """Keypoints all 1e30, all NaN or all negative-score give 0 people, and the summary says
    how many joints were ignored for which reason and how many people had none left."""
    tmp, _cams, _ = setup
    people = [[[1e30, 1e30, 0.9]] * 14, [[float("nan"), 1.0, 0.9]] * 14, [[5.0, 5.0, -1.0]] * 14]
    (tmp_path / "in.jsonl").write_text(
        json.dumps(
            {"stamp_ns": 1, "views": {"c0": [{"layout": "cmu14", "keypoints": kp} for kp in people]}},
            allow_nan=True,
        )
        + "\n"
    )
    rc = main(lift_args(tmp, *_files(tmp_path), *FAST))
    err = capsys.readouterr().err
    assert rc == 0
    assert (
        "joints ignored: 14 non-finite, 14 beyond 1e+07 px, 14 score below --min-score; "
        "3 people with no usable joint"
    ) in err
    assert json.loads((tmp_path / "out.jsonl").read_text())["people"] == []


def test_lift_fails_when_every_line_is_malformed(setup, tmp_path, capsys) -> None:
    tmp, _, _ = setup
    (tmp_path / "in.jsonl").write_text("{not json\n[]\n")
    rc = main(lift_args(tmp, *_files(tmp_path)))
    err = capsys.readouterr().err
    assert rc == 2 and "all 2 line(s) malformed" in err and "Traceback" not in err
    assert not (tmp_path / "out.jsonl").exists() and not list(tmp_path.glob(".*partial"))


def test_lift_caps_people_per_view(setup, tmp_path, capsys) -> None:
    """A line of 75,000 people is skipped at once, naming --max-people; the
    lines around it are lifted."""
    import time

    tmp, cams, pose = setup
    crowd = {"layout": "cmu14", "keypoints": [[1.0, 1.0, 0.9]] * 14}
    good = json.dumps({"stamp_ns": 1, "views": _views(cams, pose, "cmu14")})
    (tmp_path / "in.jsonl").write_text(
        "\n".join([good, json.dumps({"stamp_ns": 2, "views": {"c0": [crowd] * 75_000}}), good]) + "\n"
    )
    t0 = time.monotonic()
    rc = main(lift_args(tmp, *_files(tmp_path), *FAST))
    err = capsys.readouterr().err
    assert rc == 0 and time.monotonic() - t0 < 30
    assert "75000 people, more than --max-people 50" in err
    assert "1 malformed line(s) skipped: 2 (1 too many people on camera c0)" in err
    assert len((tmp_path / "out.jsonl").read_text().splitlines()) == 2


def test_lift_stops_quietly_when_its_reader_goes_away(setup) -> None:
    """`lift --output - | head -n 1`: once the reader has closed the pipe lift stops with
    rc 0 and one line, no BrokenPipeError text."""

    tmp, cams, pose = setup
    proc = _lift_stream(tmp)
    try:
        assert proc.stdin is not None and proc.stdout is not None
        line = json.dumps({"stamp_ns": 1, "views": _views(cams, pose, "cmu14")}) + "\n"
        proc.stdin.write(line)
        proc.stdin.flush()
        assert json.loads(proc.stdout.readline())["stamp_ns"] == 1
        proc.stdout.close()  # the reader goes away
        proc.stdin.write(line * 3)
        proc.stdin.close()
        assert proc.wait(timeout=60) == 0
        err = proc.stderr.read()  # type: ignore[union-attr]
        assert "closed it after 1 line(s)" in err
        assert "Traceback" not in err and "BrokenPipe" not in err and "Exception" not in err
    finally:
        proc.kill()
        proc.wait()
