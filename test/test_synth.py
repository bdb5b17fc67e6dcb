"""Synthetic data: procedural poses, rigs, the map renderer and training scenes."""

from __future__ import annotations

import numpy as np
import pytest

from light3dpose_ros.config import GridConfig
from light3dpose_ros.layout import CMU14_LIMBS
from light3dpose_ros.letterbox import letterbox_affine
from light3dpose_ros.synth.poses import ACTIONS, min_body_distance, sample_pose, sample_scene
from light3dpose_ros.synth.render import (
    CLEAN,
    PEAK_MEDIAN,
    image_to_map,
    letterbox_map_to_image,
    render_maps,
    render_view,
)
from light3dpose_ros.synth.rigs import panoptic_hd_rigs, random_rig, rotate_rig_z
from light3dpose_ros.synth.scenes import SceneConfig, collate, draw_sample


@pytest.mark.parametrize("action", ACTIONS)
def test_poses_have_human_proportions_and_stand_on_the_floor(action: str) -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        h = rng.uniform(1.5, 2.0)
        j = sample_pose(rng, action, h)
        assert j.shape == (14, 3) and np.all(np.isfinite(j))
        assert -0.01 < j[:, 2].min() < 0.2  # touches the floor, not below
        assert j[1, 2] < h  # nose below the body height
        thigh = np.linalg.norm(j[9] - j[8]), np.linalg.norm(j[12] - j[11])
        upper_arm = np.linalg.norm(j[3] - j[2])
        assert all(0.22 * h < t < 0.27 * h for t in thigh)
        assert 0.15 * h < upper_arm < 0.19 * h
        if action == "standing":
            assert 0.78 * h < j[0, 2] < 0.88 * h  # neck height
        if action in ("sitting", "crouching"):
            assert j[0, 2] < 0.75 * h  # lower than when standing


def test_scene_people_do_not_interpenetrate() -> None:
    rng = np.random.default_rng(2)
    people = sample_scene(rng, 10, (0.0, 0.0), (2.5, 2.5), min_gap=0.18)
    assert 5 <= len(people) <= 10
    for a in range(len(people)):
        for b in range(a + 1, len(people)):
            assert min_body_distance(people[a], people[b]) >= 0.18
    assert np.abs(people[..., :2]).max() < 2.5 + 1.2


def test_random_rig_sees_the_space_centre() -> None:
    rng = np.random.default_rng(3)
    for n in (1, 4, 10):
        rig = random_rig(rng, n, (1.0, -2.0))
        assert len(rig) == n
        for cam in rig:
            uv, front = cam.project(np.array([[1.0, -2.0, 1.0]]))
            assert front[0] and cam.in_image(uv)[0]


def test_rotating_rig_and_people_together_changes_no_pixel() -> None:
    rng = np.random.default_rng(4)
    rig = random_rig(rng, 3)
    pose = sample_pose(rng)
    a = np.pi / 2
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    pivot = (0.5, 0.2)
    piv = np.array([*pivot, 0.0])
    rotated = rotate_rig_z(rig, a, pivot)
    for c, r in zip(rig, rotated):
        np.testing.assert_allclose(c.project(pose)[0], r.project((pose - piv) @ Rz.T + piv)[0], atol=1e-6)


def test_panoptic_hd_rigs_are_read_from_the_shared_data() -> None:
    rigs = panoptic_hd_rigs()
    if not rigs:
        pytest.skip("../shared/data not found")
    assert all(len(r) == 31 and r[0].width == 1920 for r in rigs)


def test_synthetic_letterbox_is_the_2d_stages_at_the_exact_scale() -> None:
    """The renderer's affine is the 2D stage's rule (letterbox_affine) at the exact scale: the
    same where the resized image has whole pixels (1312x736 -> 656x368, 1080x1920 -> 207x368),
    within 0.02 image pixels elsewhere (1920x1080 -> 654.2x368 resized to 654x368)."""
    A, shape = letterbox_map_to_image(1312, 736)
    assert shape == (46, 82)
    np.testing.assert_array_equal(A, letterbox_affine((1312, 736))[1])
    np.testing.assert_array_equal(A, [[16.0, 0.0, 7.5], [0.0, 16.0, 7.5]])
    np.testing.assert_allclose(
        letterbox_map_to_image(1080, 1920)[0], letterbox_affine((1080, 1920))[1], rtol=1e-12
    )
    for size in ((1920, 1080), (640, 480)):
        A, _ = letterbox_map_to_image(*size)
        B = letterbox_affine(size)[1]
        assert 0 < np.abs(A - B).max() < 0.02


def test_render_maps_peaks_and_paf_directions() -> None:
    uv = np.full((1, 14, 2), np.nan)
    peaks = np.zeros((1, 14))
    uv[0, 0], uv[0, 2] = (20.3, 10.6), (30.0, 10.6)  # neck -> r_shoulder along +x
    peaks[0, [0, 2]] = 0.7
    heat, paf = render_maps(uv, peaks, (46, 82))
    assert heat.shape == (14, 46, 82) and paf.shape == (13, 2, 46, 82)
    assert np.unravel_index(heat[0].argmax(), heat[0].shape) == (11, 20)
    assert 0.6 < heat[0].max() <= 0.7 and heat[1].max() == 0.0
    limb = CMU14_LIMBS.index((0, 2))
    mid = paf[limb, :, 11, 25]
    assert mid[0] > 0.7 and abs(mid[1]) < 1e-6  # points from neck to shoulder
    assert np.abs(paf[[k for k in range(13) if k != limb]]).max() == 0.0


def test_render_view_puts_joints_where_the_camera_sees_them() -> None:
    rng = np.random.default_rng(5)
    cam = random_rig(rng, 1)[0]
    pose = sample_pose(rng, "standing")
    pose[:, :2] += -pose[[8, 11], :2].mean(0)
    heat, _paf, A = render_view(rng, cam, pose, CLEAN)
    uv, front = cam.project(pose)
    m = image_to_map(uv, A)
    for j in (0, 1, 8):
        if front[j] and cam.in_image(uv[j : j + 1])[0]:
            u, v = np.round(m[j]).astype(int)
            assert heat[j, v, u] > 0.5 * PEAK_MEDIAN[j]


def test_training_samples_batch_with_padded_views_and_people() -> None:
    rng = np.random.default_rng(6)
    grid = GridConfig((16, 16, 16), 0.15, (0.0, 0.0, 1.2))
    cfg = SceneConfig(views=(1, 4), people=(1, 3))
    samples = [draw_sample(rng, cfg, grid) for _ in range(3)]
    b = collate(samples)
    V = max(len(s.cameras) for s in samples)
    assert b["heatmaps"].shape[:3] == (3, V, 14) and b["pafs"].shape[:4] == (3, V, 13, 2)
    assert b["view_mask"].sum().item() == sum(len(s.cameras) for s in samples)
    assert b["joints"].shape[2:] == (14, 3)
    assert float(b["heatmaps"].max()) <= 1.0
