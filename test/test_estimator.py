"""The Estimator: its two halves, camera handling, tracker, precision paths (no ROS)."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest
import torch
from conftest import DEMO as DATA
from conftest import clean_scene, read_image

from light3dpose_ros.config import EstimatorConfig
from light3dpose_ros.estimator import Estimator, EstimatorError, shipped_model_path
from light3dpose_ros.types import ViewMaps

CAMERAS = ["00_03", "00_06", "00_12", "00_13", "00_23"]


def config(**kw) -> EstimatorConfig:
    # one pinned path (torch fp32) on every CPU: `auto` would make these tests test another
    # backend and precision on a CPU with AMX than on one without; tests of a path name it
    cfg = EstimatorConfig(model="identity", backend="torch", precision="fp32")
    cfg.tracker.enabled = False
    cfg.decode.min_score = 0.0  # the vote-only identity net scores its people under 0.5
    cfg.views2d.input_width, cfg.views2d.input_height = 328, 184
    for k, v in kw.items():
        setattr(cfg, k, v)
    return cfg


@pytest.fixture(scope="module")
def scene(calib):
    """3 people in the middle of the Panoptic dome and the clean maps the 5 demo cameras see."""
    return clean_scene(calib, 4, tuple(CAMERAS))


@pytest.fixture(scope="module")
def estimator(calib) -> Estimator:
    torch.manual_seed(0)
    return Estimator(config(), {n: calib.cameras[n] for n in CAMERAS})


def mean_error(skel, gt: np.ndarray) -> float:
    ok = skel.valid
    return float(np.linalg.norm(skel.joints[ok] - gt[ok], axis=1).mean())


def test_fuse_finds_people_where_they_are(estimator: Estimator, scene) -> None:
    """Even the untrained identity network (the mean over views of the lifted maps) puts every
    skeleton it decodes on one of the real people."""
    people, maps = scene
    estimator.timing.clear()
    t0 = time.perf_counter()
    found = estimator.fuse(maps, 0)
    wall_ms = 1e3 * (time.perf_counter() - t0)
    assert found, "no people decoded from clean maps of 5 views"
    for skel in found:
        assert skel.num_joints >= 8 and np.isnan(skel.joints[~skel.valid]).all()
        assert min(mean_error(skel, gt) for gt in people) < 0.2
    # the half that ran reports its own time, in ms, within the call's wall time
    assert set(estimator.timing) == {"fuse_ms"}
    assert 0 < estimator.timing["fuse_ms"] <= wall_ms


def test_fuse_takes_any_subset_of_views(estimator: Estimator, scene) -> None:
    """3 of the 5 views: the untrained vote still puts skeletons on at least 2 of the 3 people
    (within 5 cm); no view at all gives nobody."""
    people, maps = scene
    found = estimator.fuse({n: maps[n] for n in CAMERAS[:3]}, 0)
    assert sum(any(mean_error(s, gt) < 0.05 for s in found) for gt in people) >= 2
    assert estimator.fuse({}, 0) == []
    assert len(estimator._tensors) <= 64


def test_fuse_rejects_views_with_different_map_sizes(estimator: Estimator, scene) -> None:
    _, maps = scene
    odd = maps["00_03"]
    small = ViewMaps(
        odd.camera, odd.heatmaps[:, :20, :30].copy(), odd.pafs[:, :, :20, :30].copy(), odd.map_to_image
    )
    with pytest.raises(EstimatorError, match="one size"):
        estimator.fuse({"00_03": small, "00_06": maps["00_06"]}, 0)


def test_scaled_intrinsics_project_like_the_full_image(estimator: Estimator, calib) -> None:
    full = calib.cameras["00_12"]
    small = estimator.camera_for_image("00_12", 480, 270)
    assert (small.width, small.height) == (480, 270)
    X = np.array([[0.2, -0.3, 1.1], [0.5, 0.4, 0.3]])
    uv_full, _ = full.project(X)
    uv_small, _ = small.project(X)
    assert np.allclose(uv_small, (uv_full + 0.5) * 0.25 - 0.5, atol=1e-6)
    assert estimator.camera_for_image("00_12", 1920, 1080) is estimator.cameras["00_12"]
    with pytest.raises(EstimatorError, match="not a uniform rescale"):
        estimator.camera_for_image("00_12", 480, 480)
    with pytest.raises(EstimatorError, match="'nope' is not in the calibration"):
        estimator.camera_for_image("nope", 480, 270)


def test_update_camera_changes_the_result(calib, scene) -> None:
    _, maps = scene
    est = Estimator(config(), {n: calib.cameras[n] for n in CAMERAS})
    before = est.fuse(maps, 0)
    cam = calib.cameras["00_03"]
    moved = cam.with_intrinsics(cam.K * np.array([[1.3], [1.3], [1.0]]), cam.dist, cam.width, cam.height)
    est.update_camera("00_03", moved)
    assert est.cameras["00_03"] is moved  # (cached camera tensors are keyed by the values)
    shifted = {
        n: (ViewMaps(moved, m.heatmaps, m.pafs, m.map_to_image) if n == "00_03" else m)
        for n, m in maps.items()
    }
    after = est.fuse(shifted, 0)
    assert [s.joints.round(3).tolist() for s in after] != [s.joints.round(3).tolist() for s in before]


def test_tracker_gives_ids_and_reset_restarts_them(calib, scene) -> None:
    _, maps = scene
    cfg = config()
    cfg.tracker.enabled = True
    cfg.tracker.birth_frames = 2
    est = Estimator(cfg, {n: calib.cameras[n] for n in CAMERAS})
    first = est.fuse(maps, 0)
    second = est.fuse(maps, 200_000_000)
    assert first == []  # not yet confirmed (birth after 2 frames)
    assert second and sorted(s.id for s in second) == list(range(len(second)))
    est.reset()
    assert est.fuse(maps, 400_000_000) == []


def test_bf16_path_agrees_with_fp32(calib, scene) -> None:
    _, maps = scene
    cams = {n: calib.cameras[n] for n in CAMERAS}
    fp32 = Estimator(config(precision="fp32"), cams)
    bf16 = Estimator(config(precision="bf16"), cams)  # torch bf16 autocast: bf16 on any CPU
    assert bf16.precision == "bf16" and "precision bf16" in bf16.describe()
    assert "precision fp32" in fp32.describe()
    x = torch.rand(1, fp32.net_cfg.in_channels, *fp32.grid.shape, generator=torch.Generator().manual_seed(0))
    with torch.inference_mode():
        rounding = float((fp32._run_net(x) - bf16._run_net(x)).abs().max())
    assert 0 < rounding < 0.1  # the bf16 path did run in bf16
    a, b = fp32.fuse(maps, 0), bf16.fuse(maps, 0)
    assert len(a) == len(b)
    for sa in a:
        sb = min(b, key=lambda s: mean_error(s, np.nan_to_num(sa.joints)))
        both = sa.valid & sb.valid
        assert np.linalg.norm(sa.joints[both] - sb.joints[both], axis=1).max() < 0.05


def test_views_of_real_images_hold_the_people(estimator: Estimator) -> None:
    names = ["00_12", "00_13"]
    images = {
        n: cv2.resize(read_image(DATA / n / f"{n}_00004500.jpg"), (480, 270), interpolation=cv2.INTER_AREA)
        for n in names
    }
    estimator.timing.clear()
    t0 = time.perf_counter()
    views = estimator.views(images, 7)
    wall_ms = 1e3 * (time.perf_counter() - t0)
    assert set(estimator.timing) == {"views_ms"}
    assert 0 < estimator.timing["views_ms"] <= wall_ms
    assert set(views) == set(names)
    for vm in views.values():
        assert vm.heatmaps.shape == (14, 23, 41) and vm.stamp_ns == 7
        assert (vm.camera.width, vm.camera.height) == (480, 270)
        assert vm.heatmaps.max() > 0.3  # people are there


def test_setup_errors_are_clear(calib) -> None:
    if not torch.cuda.is_available():  # (with CUDA there is nothing to refuse)
        with pytest.raises(EstimatorError, match="CUDA is not available"):
            Estimator(config(device="cuda"), {"00_03": calib.cameras["00_03"]})
    with pytest.raises(EstimatorError, match=r"estimator\.device"):
        Estimator(config(device="not_a_device"), {"00_03": calib.cameras["00_03"]})
    cfg = config()
    cfg.grid.shape = (30, 32, 16)
    with pytest.raises(EstimatorError, match="divisible by 4"):
        Estimator(cfg, {"00_03": calib.cameras["00_03"]})


def test_the_shipped_model_finds_the_three_demo_people(calib) -> None:
    try:
        shipped_model_path()
    except EstimatorError as exc:
        pytest.skip(f"no shipped model yet: {exc}")
    cfg = EstimatorConfig()
    cfg.tracker.enabled = False
    est = Estimator(cfg, {n: calib.cameras[n] for n in CAMERAS})
    images = {
        n: cv2.resize(read_image(DATA / n / f"{n}_00004500.jpg"), (960, 540), interpolation=cv2.INTER_AREA)
        for n in CAMERAS
    }
    # in one call and in the node's two halves (2D views, then the 3D fusion)
    for people in (est.estimate(images, 0), est.fuse(est.views(images, 0), 0)):
        assert len(people) == 3, [(s.num_joints, round(s.score, 2)) for s in people]
