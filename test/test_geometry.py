"""Camera model and calibration files: exactness against OpenCV and clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import yaml
from conftest import DEMO_CAMERAS

from light3dpose_ros.calib.load import load_calibration
from light3dpose_ros.calib.ours import save_calibration
from light3dpose_ros.calib.panoptic import PANOPTIC_TO_WORLD
from light3dpose_ros.calib.rig import Calibration
from light3dpose_ros.geometry import Camera, CameraError, look_at, project_torch, triangulate
from light3dpose_ros.model.unproject import stack_cameras


def _raw_panoptic(demo_dir: Path) -> dict:
    data = json.loads((demo_dir / "camera_parameters.json").read_text())
    return {c["name"]: c for c in data["cameras"]}


def _trusted(cam: Camera, pts: np.ndarray) -> np.ndarray:
    """Points in front of `cam` inside its distortion trust region (r^2 < cam.r2_limit): far
    outside it pixels reach 1e10 and two correct implementations differ in the 14th digit."""
    pc = pts @ cam.R.T + cam.t
    with np.errstate(divide="ignore", invalid="ignore"):
        r2 = (pc[:, 0] ** 2 + pc[:, 1] ** 2) / pc[:, 2] ** 2
    return (pc[:, 2] > 0) & (r2 < cam.r2_limit)


def _world_points(n: int = 400, seed: int = 0) -> np.ndarray:
    """Points in our world (metres, z up) around the Panoptic stage, people height."""
    rng = np.random.default_rng(seed)
    return rng.uniform([-2.5, -2.5, 0.0], [2.5, 2.5, 2.2], size=(n, 3))


def test_panoptic_to_yaml_and_back_matches_cv2_on_raw_parameters(demo_dir, tmp_path):
    calib = load_calibration(demo_dir / "camera_parameters.json").subset(DEMO_CAMERAS)
    out = tmp_path / "cams.yaml"
    save_calibration(calib, out)
    back = load_calibration(out)
    assert sorted(back.cameras) == sorted(DEMO_CAMERAS)
    raw = _raw_panoptic(demo_dir)
    pts = _world_points()
    pts_pan_cm = (pts @ PANOPTIC_TO_WORLD) * 100.0  # ours -> Panoptic: X_pan = A^T X_ours * 100
    checked = 0
    for name in DEMO_CAMERAS:
        c = raw[name]
        R = np.asarray(c["R"], float)
        t = np.asarray(c["t"], float).reshape(3)
        in_front = (pts_pan_cm @ R.T + t)[:, 2] > 0
        ref, _ = cv2.projectPoints(
            pts_pan_cm[in_front],
            cv2.Rodrigues(R)[0],
            t,
            np.asarray(c["K"], float),
            np.asarray(c["distCoef"], float),
        )
        ref = ref.reshape(-1, 2)
        pc = (pts_pan_cm @ R.T + t)[in_front]
        r2 = (pc[:, 0] ** 2 + pc[:, 1] ** 2) / pc[:, 2] ** 2
        for cam in (calib.cameras[name], back.cameras[name]):
            uv, front = cam.project(pts)
            np.testing.assert_array_equal(front, in_front)
            # where the distortion model is trusted (far outside the view, at r^2 of hundreds,
            # pixels reach 1e6 and float round-off alone exceeds 1e-6 px)
            trusted = r2 < cam.r2_limit
            assert np.abs(uv[in_front][trusted] - ref[trusted]).max() < 1e-6
            checked += int(trusted.sum())
    assert checked > 1000


def test_torch_projection_matches_numpy_batched(demo_dir):
    calib = load_calibration(demo_dir / "camera_parameters.json").subset(DEMO_CAMERAS)
    pts = _world_points(200)
    cams = list(calib.cameras.values())
    stacked = stack_cameras(cams, np.zeros((len(cams), 2, 3)), dtype=torch.float64)
    params = {k: getattr(stacked, k)[0] for k in ("K", "dist", "R", "t")}
    uv, z = project_torch(torch.as_tensor(pts)[None], **params)  # (V, P, 2)
    assert uv.shape == (len(cams), 200, 2)
    for i, cam in enumerate(cams):
        ref, front = cam.project(pts)
        np.testing.assert_array_equal((z[i] > 0).numpy(), front)
        trusted = _trusted(cam, pts)
        assert trusted.sum() > 50
        assert np.abs(uv[i].numpy()[trusted] - ref[trusted]).max() < 1e-6


def test_triangulation_inverts_the_distorted_projection(demo_dir):
    """DLT on the real (distorted) Panoptic cameras: exact pixels give the points back; a point
    valid in one view only is NaN; pixel noise gives a proportionate error."""
    calib = load_calibration(demo_dir / "camera_parameters.json").subset(DEMO_CAMERAS)
    cams = list(calib.cameras.values())
    pts = np.random.default_rng(0).uniform([-1.5, -1.5, 0.0], [1.5, 1.5, 2.0], (100, 3))
    uv = np.stack([c.project(pts)[0] for c in cams])  # (V, N, 2)
    valid = np.stack([c.in_image(np.nan_to_num(u, nan=-1e9)) for c, u in zip(cams, uv)])
    valid[:, :5] = False
    valid[0, :5] = True  # one view only
    out = triangulate(cams, uv, valid)
    two = valid.sum(0) >= 2
    assert np.isnan(out[:5]).all() and two[5:].mean() > 0.7
    # 10 um: the undistortion is iterative and the DLT an SVD, so the last digits depend on the
    # CPU's kernels (FMA, vector width); noise of 2 px below gives errors 10x to 1000x larger
    assert np.abs(out[two] - pts[two]).max() < 1e-5
    noisy = triangulate(cams, uv + np.random.default_rng(1).normal(0, 2.0, uv.shape), valid)
    err = np.linalg.norm(noisy[two] - pts[two], axis=-1)
    assert 1e-4 < np.median(err) < 0.02  # 2 px at ~4 m: mm-cm


def test_points_behind_camera_are_flagged():
    R, t = look_at([0, -3, 1.5], [0, 0, 1.0])
    cam = Camera("c", np.array([[500, 0, 320], [0, 500, 240], [0, 0, 1.0]]), np.zeros(5), R, t, 640, 480)
    uv, front = cam.project(np.array([[0, 0, 1.0], [0, -6, 1.5]]))
    assert front.tolist() == [True, False]
    assert np.all(np.isfinite(uv[0])) and np.all(np.isnan(uv[1]))
    # the camera looks at its target: the target projects near the principal point
    assert np.abs(uv[0] - [320, 240]).max() < 60
    np.testing.assert_allclose(cam.center, [0, -3, 1.5], atol=1e-12)


def test_scaled_camera_projects_like_the_resized_image():
    """A uniform resize by s moves every pixel (centres at integers) to (u + 0.5) s - 0.5,
    whatever the distortion and skew; the optical axis stays on the principal point."""
    R, t = look_at([0, -3, 1.5], [0, 0, 1.0])
    cam = Camera(
        "c",
        np.array([[800, 2.0, 639.5], [0, 810, 359.5], [0, 0, 1.0]]),
        np.array([-0.2, 0.05, 0.001, -0.002, 0.01]),
        R,
        t,
        1280,
        720,
    )
    small = cam.scaled(320, 180)
    assert (small.width, small.height) == (320, 180)
    np.testing.assert_allclose(small.K, [[200, 0.5, 159.5], [0, 202.5, 89.5], [0, 0, 1.0]])
    pts = np.array([[0.0, 0.0, 1.0], [0.5, -0.8, 1.6], [-1.0, 0.7, 0.2]])
    uv, ok = cam.project(pts)
    uv_small, _ = small.project(pts)
    assert ok.all()
    np.testing.assert_allclose(uv_small, (uv + 0.5) * 0.25 - 0.5, atol=1e-9)
    np.testing.assert_array_equal(small.dist, cam.dist)


def test_from_camera_info_and_unsupported_model():
    R, t = look_at([2, 0, 2], [0, 0, 1])
    k = [600, 0, 320, 0, 600, 240, 0, 0, 1]
    cam = Camera.from_camera_info(
        "cam",
        k=k,
        d=[0.1, -0.05, 0.001, 0.002, 0.0],
        distortion_model="plumb_bob",
        width=640,
        height=480,
        R=R,
        t=t,
    )
    assert cam.has_distortion and cam.width == 640
    with pytest.raises(CameraError, match="distortion model 'equidistant' is not supported"):
        Camera.from_camera_info(
            "cam", k=k, d=[0, 0, 0, 0], distortion_model="equidistant", width=640, height=480, R=R, t=t
        )
    with pytest.raises(CameraError, match="K must be 9 finite numbers"):
        Camera.from_camera_info(
            "cam", k=[float("nan"), *k[1:]], d=[], distortion_model="none", width=640, height=480, R=R, t=t
        )


def _good_yaml() -> dict:
    R, t = look_at([3, 0, 2], [0, 0, 1])
    return {
        "cameras": {
            "cam0": {
                "width": 640,
                "height": 480,
                "K": [500.0, 0, 320, 0, 500, 240, 0, 0, 1],
                "dist": [0.0] * 5,
                "R": R.ravel().tolist(),
                "t": t.tolist(),
            }
        },
        "space": {"center": [0, 0, 1], "size": [4, 4, 2]},
    }


def _write(tmp_path: Path, data: dict) -> Path:
    p = tmp_path / "calib.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_good_yaml_roundtrip(tmp_path):
    calib = load_calibration(_write(tmp_path, _good_yaml()))
    assert isinstance(calib, Calibration) and calib.space is not None
    assert calib.space.size == (4.0, 4.0, 2.0)


def test_voxelpose_json(tmp_path):
    R, t = look_at([3, 1, 2], [0, 0, 1])
    centre_mm = (-R.T @ t) * 1000
    entry = {
        "R": R.tolist(),
        "T": centre_mm.reshape(3, 1).tolist(),
        "fx": 1000.0,
        "fy": 1001.0,
        "cx": 516.0,
        "cy": 388.0,
        "k": [[0.01], [-0.002], [0.0]],
        "p": [[0.0001], [0.0002]],
    }
    p = tmp_path / "calibration_shelf.json"
    p.write_text(json.dumps({"0": entry}))
    cam = load_calibration(p).cameras["0"]
    np.testing.assert_allclose(cam.t, t, atol=1e-9)
    assert (cam.width, cam.height) == (1032, 776)
    pts = _world_points(50)
    uv, _front = cam.project(pts)
    trusted = _trusted(cam, pts)
    assert trusted.sum() > 20
    ref, _ = cv2.projectPoints(
        pts[trusted], cv2.Rodrigues(R)[0], t, cam.K, np.array([0.01, -0.002, 0.0001, 0.0002, 0.0])
    )
    assert np.abs(uv[trusted] - ref.reshape(-1, 2)).max() < 1e-6
