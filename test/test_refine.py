"""Joint refinement on the 2D heatmaps (decode/refine.py) with rendered maps of known people."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from light3dpose_ros.config import DecodeConfig
from light3dpose_ros.decode.refine import refine_joints
from light3dpose_ros.decode.sampling import MapProjector
from light3dpose_ros.model.unproject import stack_cameras
from light3dpose_ros.synth.poses import sample_scene
from light3dpose_ros.synth.render import CLEAN
from light3dpose_ros.synth.rigs import random_rig
from light3dpose_ros.synth.scenes import render_sample
from light3dpose_ros.types import Skeleton3D


def _scene(seed: int, people: int, views: int):
    rng = np.random.default_rng(seed)
    gt = sample_scene(rng, people, (0.0, 0.0), (1.5, 1.5))
    sample = render_sample(rng, gt, random_rig(rng, views), CLEAN)
    heat = torch.from_numpy(sample.heatmaps[None]).float()
    cams = stack_cameras(sample.cameras, sample.map_to_image)
    return rng, gt, heat, cams


def test_perturbed_joints_return_to_the_heatmap_peaks() -> None:
    rng, gt, heat, cams = _scene(3, 2, 4)
    offset = rng.uniform(-0.08, 0.08, gt.shape)  # up to 8 cm per axis
    people = [Skeleton3D(g + o, np.full(14, 0.9), 0.8) for g, o in zip(gt, offset)]
    out = refine_joints(people, heat, MapProjector(cams), DecodeConfig())
    before = np.linalg.norm(offset, axis=-1)
    after = np.linalg.norm(np.stack([p.joints for p in out]) - gt, axis=-1)
    assert np.median(before) > 0.05
    assert np.median(after) < 0.01, np.round(100 * after, 1)
    assert (after < 0.03).mean() > 0.9
    assert [p.extra["refined"] for p in out] == [14, 14]
    assert [p.score for p in out] == [0.8, 0.8]  # scores are kept


def test_with_the_pafs_perturbed_joints_still_return_to_the_peaks() -> None:
    """refine_paf ranks the coarse maxima by the limb field to the parent joint: on clean maps of
    three people it must still bring every joint back."""
    rng = np.random.default_rng(7)
    gt = sample_scene(rng, 3, (0.0, 0.0), (1.5, 1.5))
    sample = render_sample(rng, gt, random_rig(rng, 5), CLEAN)
    heat = torch.from_numpy(sample.heatmaps[None]).float()
    paf = torch.from_numpy(sample.pafs[None]).float()
    cams = stack_cameras(sample.cameras, sample.map_to_image)
    people = [Skeleton3D(g + rng.uniform(-0.08, 0.08, g.shape), np.full(14, 0.9), 0.8) for g in gt]
    out = refine_joints(people, heat, MapProjector(cams), DecodeConfig(), paf=paf)
    after = np.linalg.norm(np.stack([p.joints for p in out]) - gt, axis=-1)
    assert np.median(after) < 0.01 and (after < 0.05).mean() > 0.95, np.round(100 * after, 1)


def test_refinement_is_off_when_disabled_and_completion_fills_a_missing_joint() -> None:
    _, gt, heat, cams = _scene(4, 1, 3)
    joints = gt[0] + 0.05
    joints[4] = np.nan  # the right wrist
    person = Skeleton3D(joints, np.where(np.isfinite(joints[:, 0]), 0.9, 0.0), 0.7)
    off = refine_joints([person], heat, MapProjector(cams), dataclasses.replace(DecodeConfig(), refine=False))
    assert off[0] is person
    no_fill = dataclasses.replace(DecodeConfig(), complete=False)
    kept = refine_joints([person], heat, MapProjector(cams), no_fill)[0]
    assert np.isnan(kept.joints[4]).all() and kept.joint_scores[4] == 0.0
    assert np.linalg.norm(kept.joints[0] - gt[0, 0]) < np.linalg.norm(joints[0] - gt[0, 0])
    filled = refine_joints([person], heat, MapProjector(cams), DecodeConfig())[0]
    assert filled.extra["completed"] == 1
    assert np.linalg.norm(filled.joints[4] - gt[0, 4]) < 0.03
    assert filled.joint_scores[4] == DecodeConfig().refine_min_heat


def test_completion_does_not_take_another_persons_joint() -> None:
    """Two people; one lacks its left wrist. The search must not claim the other's."""
    _, gt, heat, cams = _scene(8, 2, 4)
    joints = gt.copy()
    joints[0, 7] = np.nan
    people = [Skeleton3D(j, np.where(np.isfinite(j[:, 0]), 0.9, 0.0), 0.7) for j in joints]
    out = refine_joints(people, heat, MapProjector(cams), DecodeConfig())
    assert np.linalg.norm(out[0].joints[7] - gt[0, 7]) < 0.03
    assert np.linalg.norm(out[1].joints[7] - gt[1, 7]) < 0.03


def test_a_joint_seen_by_one_view_keeps_its_depth() -> None:
    """One view constrains a ray only: the joint must not slide along it."""
    _, gt, heat, cams = _scene(5, 1, 1)
    person = Skeleton3D(gt[0] + np.array([0.05, -0.04, 0.03]), np.full(14, 0.9), 0.7)
    out = refine_joints([person], heat, MapProjector(cams), DecodeConfig())[0]
    np.testing.assert_array_equal(out.joints, person.joints)
    assert out.extra["refined"] == 0


def test_a_joint_that_would_move_beyond_the_radius_is_kept_or_dropped() -> None:
    """A refined point farther than refine_radius is never taken: the decoded joint stays
    (refine_drop off) or is removed so that completion can search it again (refine_drop on)."""
    _, gt, heat, cams = _scene(6, 1, 4)
    person = Skeleton3D(gt[0] + np.array([0.0, 0.12, 0.0]), np.full(14, 0.9), 0.7)
    tight = dataclasses.replace(DecodeConfig(), refine_radius=0.05, complete=False)
    kept = refine_joints([person], heat, MapProjector(cams), dataclasses.replace(tight, refine_drop=False))[0]
    np.testing.assert_array_equal(kept.joints, person.joints)
    assert refine_joints([person], heat, MapProjector(cams), tight) == []  # no joint left
    loose = refine_joints([person], heat, MapProjector(cams), DecodeConfig())[0]
    assert np.median(np.linalg.norm(loose.joints - gt[0], axis=-1)) < 0.02
    assert loose.extra["refined"] == 14


def test_joints_no_view_shows_come_from_the_volume_heatmap_with_a_low_score() -> None:
    """The right wrist is in no view's heatmap; the network's 3D heatmap peaks at the GT wrist.
    Completion from the volume puts it there (within the shell's spacing), scores it below
    refine_min_heat and does not count it towards min_joints."""
    from light3dpose_ros.model.targets import make_heatmaps
    from light3dpose_ros.model.voxels import CPU_GRID

    _, gt, heat, cams = _scene(4, 1, 3)
    heat[:, :, 4] = 0.0  # no view shows it
    volume = (
        0.6 * make_heatmaps(torch.as_tensor(gt[None], dtype=torch.float32), CPU_GRID, 0.15)[0]
    )  # (14, X, Y, Z)
    joints = gt[0].copy()
    joints[4] = np.nan
    person = Skeleton3D(joints, np.where(np.isfinite(joints[:, 0]), 0.9, 0.0), 0.7)
    cfg = DecodeConfig()
    without = refine_joints([person], heat, MapProjector(cams), cfg)[0]  # no volume given
    assert np.isnan(without.joints[4]).all()
    out = refine_joints([person], heat, MapProjector(cams), cfg, volume, CPU_GRID)[0]
    assert out.extra["from_volume"] == 1 and out.extra["completed"] == 0
    assert out.extra["volume_joints"] == [4]  # Skeleton3D.msg's SOURCE_VOLUME
    assert np.linalg.norm(out.joints[4] - gt[0, 4]) < 0.08
    assert 0.0 < out.joint_scores[4] < cfg.refine_min_heat
    off = refine_joints(
        [person], heat, MapProjector(cams), dataclasses.replace(cfg, complete_volume=False), volume, CPU_GRID
    )[0]
    assert np.isnan(off.joints[4]).all()
    # Guesses do not keep a person alive: 13 supported joints < min_joints 14 -> removed.
    assert (
        refine_joints(
            [person], heat, MapProjector(cams), dataclasses.replace(cfg, min_joints=14), volume, CPU_GRID
        )
        == []
    )


def test_the_volume_prior_adds_the_networks_heatmap_but_does_not_bias_a_sharp_vote() -> None:
    """refine_prior adds the network's 3D heatmap / (views seeing the point) to the vote. With
    8 clean views and a network heatmap 10 cm off, the refined joints stay on the 2D peaks;
    the vote itself rises by exactly the prior term."""
    from light3dpose_ros.decode.sampling import MapProjector, ViewHeat, VolumeHeat
    from light3dpose_ros.decode.search import Vote
    from light3dpose_ros.model.targets import make_heatmaps
    from light3dpose_ros.model.voxels import CPU_GRID

    rng, gt, heat, cams = _scene(3, 2, 8)
    off = torch.as_tensor(gt[None] + 0.1, dtype=torch.float32)
    volume = 0.6 * make_heatmaps(off, CPU_GRID, 0.15)[0]
    people = [Skeleton3D(g + rng.uniform(-0.05, 0.05, g.shape), np.full(14, 0.9), 0.8) for g in gt]
    out = refine_joints(people, heat, MapProjector(cams), DecodeConfig(), volume, CPU_GRID)
    err = np.linalg.norm(np.stack([p.joints for p in out]) - gt, axis=-1)
    assert np.median(err) < 0.015, np.round(100 * err, 1)
    vol = VolumeHeat(volume, CPU_GRID)
    views = ViewHeat(heat, MapProjector(cams))
    pts = torch.as_tensor(gt[:, None, 0] + 0.1, dtype=torch.float32)  # (2, 1, 3) necks + 10 cm
    joint = torch.zeros(2, dtype=torch.long)
    cfg = DecodeConfig()
    plain = Vote(views, None, cfg)
    with_prior = Vote(views, vol, cfg)
    seen = views.per_view(joint, pts)[1].sum(0).float()
    expected = plain(joint, pts) + 0.8 / seen.clamp_min(3) * vol.at(joint, pts)
    assert torch.allclose(with_prior(joint, pts), expected)
    assert torch.all(vol.at(joint, pts) > 0.4)  # near the volume peak (trilinear)


def test_the_2d_pafs_tell_which_wrist_belongs_to_the_elbow() -> None:
    """Person A lacks its right wrist; another right forearm (wrist peak and PAF, of a person
    the decoder did not find) lies 25 cm to the side, its wrist peaking higher in every view.
    Ranked by heatmap alone, completion takes that wrist; with the PAF limb score
    (refine_paf) it takes A's, whose forearm field joins A's elbow."""
    rng = np.random.default_rng(5)
    a = sample_scene(rng, 1, (0.0, 0.0), (0.3, 0.3))[0]
    b = a + np.array([0.25, 0.0, 0.0])
    rig = random_rig(rng, 6)
    sa = render_sample(rng, a[None], rig, CLEAN)
    sb = render_sample(rng, b[None], rig, CLEAN)
    heat = 0.85 * sa.heatmaps
    heat[:, 4] = np.maximum(heat[:, 4], sb.heatmaps[:, 4])  # the other wrist
    paf = sa.pafs.copy()
    paf[:, 3] += sb.pafs[:, 3]  # the other forearm
    heat_t, paf_t = torch.from_numpy(heat[None]).float(), torch.from_numpy(paf[None]).float()
    cams = stack_cameras(sa.cameras, sa.map_to_image)
    joints = a.copy()
    joints[4] = np.nan  # A's right wrist
    person = Skeleton3D(joints, np.where(np.isfinite(joints[:, 0]), 0.9, 0.0), 0.8)
    cfg = dataclasses.replace(DecodeConfig(), complete_volume=False)
    trapped = refine_joints(
        [person], heat_t, MapProjector(cams), dataclasses.replace(cfg, refine_paf=0.0), paf=paf_t
    )[0]
    assert np.linalg.norm(trapped.joints[4] - b[4]) < 0.05  # the trap works
    with_paf = refine_joints([person], heat_t, MapProjector(cams), cfg, paf=paf_t)[0]
    # A's wrist (the fine search may slide a few cm: at 25 cm the views' peaks overlap).
    assert np.linalg.norm(with_paf.joints[4] - a[4]) < 0.1, with_paf.joints[4] - a[4]
    assert np.linalg.norm(with_paf.joints[4] - b[4]) > 0.15
    assert with_paf.extra["completed"] == 1


def test_distinct_maxima_equal_greedy_suppression_by_distance() -> None:
    """The neighbour-table NMS picks exactly what greedy suppression by distance picks (best
    point, drop all within the spacing, repeat), ties by index, rows that run short repeat 0:
    on the search cube and on the completion shells (rows of different limbs, padded)."""
    from light3dpose_ros.decode.complete import shell_tables
    from light3dpose_ros.decode.search import cube_neighbours, cube_offsets, distinct_maxima

    def greedy(score: torch.Tensor, points: torch.Tensor, count: int, spacing: float):
        s, out, rows = score.clone(), [], torch.arange(len(score))
        for _ in range(min(count, s.shape[1])):
            k = s.argmax(1)
            out.append(k)
            near = (points - points[rows, k][:, None]).norm(dim=-1) < spacing
            s = s.masked_fill(near, float("-inf"))
        return torch.stack(out, 1)

    gen = torch.Generator().manual_seed(0)
    cube = torch.as_tensor(cube_offsets(7, 0.05))
    table = cube_neighbours(7, 0.05, 0.06)
    for trial in range(20):
        score = torch.rand(5, len(cube), generator=gen)
        if trial % 3 == 0:
            score = (score * 4).round()  # many ties
        if trial % 5 == 0:
            score[:, 30:] = float("-inf")  # rows run short
        points = torch.rand(5, 1, 3, generator=gen) + cube[None]
        for count in (1, 8, 60):
            assert torch.equal(distinct_maxima(score, table, count), greedy(score, points, count, 0.06))
    shell, size, tables = shell_tables((0.5, 1.5), 0.06, 200, 0.08)
    offsets = torch.as_tensor(shell)
    for trial in range(10):
        limbs = torch.randint(0, 13, (6,), generator=gen)
        M = int(size[limbs.numpy()].max())
        points = offsets[limbs, :M]
        score = torch.exp(-((points - points[:, :1]) ** 2).sum(-1) / 0.02)  # one smooth peak
        if trial % 2:
            score = torch.rand(6, M, generator=gen)
        pad = torch.arange(M)[None] >= torch.as_tensor(size[limbs.numpy()])[:, None]
        score = score.masked_fill(pad, float("-inf"))  # shorter shells
        assert torch.equal(distinct_maxima(score, tables, 40, limbs.numpy()), greedy(score, points, 40, 0.08))


def test_the_estimator_keeps_camera_constants_per_rig() -> None:
    """The Estimator's one cache of camera constants (CameraTensors and MapProjector) is reused
    for the same camera values and rebuilt when they change."""
    from types import SimpleNamespace

    from light3dpose_ros.config import EstimatorConfig
    from light3dpose_ros.estimator import Estimator

    rng = np.random.default_rng(3)
    cams = random_rig(rng, 2)
    A = np.array([[8.0, 0.0, 3.5], [0.0, 8.0, 3.5]])
    est = Estimator(EstimatorConfig(model="identity"), {})

    def views(rig: list) -> list:
        return [SimpleNamespace(camera=c, map_to_image=A.copy()) for c in rig]

    first = est._camera_tensors(["a", "b"], views(cams))
    again = est._camera_tensors(["a", "b"], views([dataclasses.replace(c) for c in cams]))
    assert again[0] is first[0] and again[1] is first[1]
    moved = [dataclasses.replace(cams[0], t=cams[0].t + 0.1), cams[1]]
    other = est._camera_tensors(["a", "b"], views(moved))
    assert other[1] is not first[1]
    p = torch.tensor([[0.1, 0.2, 1.0]])
    assert not torch.equal(other[1](p)[0], first[1](p)[0])


def test_batched_sampling_equals_map_grid_and_per_joint_sampling() -> None:
    """MapProjector sees what model/unproject.map_grid sees; ViewHeat (every row on its own
    joint's map of the atlas) gives what sampling that joint's padded map alone gives; the
    volume atlas gives what trilinear sampling of that joint's volume alone gives."""
    import torch.nn.functional as F

    from light3dpose_ros.decode.sampling import ViewHeat, VolumeHeat
    from light3dpose_ros.model.unproject import map_grid, pad_maps
    from light3dpose_ros.model.voxels import CPU_GRID

    _rng, gt, heat, cams = _scene(3, 2, 4)
    gen = torch.Generator().manual_seed(1)
    points = torch.as_tensor(gt.reshape(-1, 1, 3), dtype=torch.float32) + 1.5 * torch.randn(
        28, 50, 3, generator=gen
    )  # some leave the views
    joint = torch.arange(14).repeat(2)
    project = MapProjector(cams)
    grid, seen = map_grid(
        points.reshape(1, 1, -1, 3),
        cams.K,
        cams.dist,
        cams.R,
        cams.t,
        cams.map_to_image,
        cams.image_size,
        heat.shape[-2:],
    )
    _, _, mine = project(points.reshape(-1, 3))
    assert torch.equal(mine, seen[0]) and 0.2 < seen.float().mean() < 0.9
    values, vseen = ViewHeat(heat, project).per_view(joint, points)
    padded = pad_maps(heat[0])  # (V, 14, h', w')
    for k in range(0, 28, 5):
        ref = F.grid_sample(
            padded[:, joint[k], None],
            grid[0].reshape(4, 28, 50, 2)[:, k, None],
            mode="bicubic",
            padding_mode="zeros",
            align_corners=False,
        )
        assert torch.allclose(values[:, k], ref[:, 0, 0] * vseen[:, k], atol=1e-4)  # float32 rows
    volume = torch.rand(53, *CPU_GRID.shape, generator=gen)
    got = VolumeHeat(volume, CPU_GRID).at(joint, points)
    from light3dpose_ros.decode.skeletons import sample_volume

    for k in range(0, 28, 5):
        want = sample_volume(volume[joint[k], None], CPU_GRID, points[k].double().numpy())
        np.testing.assert_allclose(got[k].numpy(), want[0], atol=1e-4)
