"""Round trip GT poses -> 3D targets -> sub-voxel peaks -> 3D PAF decoder -> the same people."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from light3dpose_ros.config import DecodeConfig
from light3dpose_ros.decode.peaks import find_peaks
from light3dpose_ros.decode.skeletons import decode
from light3dpose_ros.eval.metrics import evaluate, match
from light3dpose_ros.layout import STANDING_TEMPLATE as TEMPLATE
from light3dpose_ros.model.targets import make_targets
from light3dpose_ros.model.voxels import CPU_GRID, VoxelGrid


def people(n: int, rng: np.random.Generator, half: float) -> np.ndarray:
    """n template people (scaled, jittered, rotated about z) at random places in [-half, half]^2
    on a jittered lattice (so that crowds of 20 stay ~1 m apart, as real people do)."""
    kx = int(np.ceil(np.sqrt(n)))
    ky = int(np.ceil(n / kx))
    cell = 2 * half / np.array([kx, ky])
    cells = rng.permutation(kx * ky)[:n]
    centres = [
        (np.array([c % kx, c // kx]) + 0.5) * cell
        - half
        + rng.uniform(-0.5, 0.5, 2) * np.maximum(cell - 0.9, 0)
        for c in cells
    ]
    out = []
    for c in centres:
        yaw = rng.uniform(0, 2 * np.pi)
        Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        body = TEMPLATE * rng.uniform(0.9, 1.1) + rng.normal(0, 0.03, TEMPLATE.shape)
        out.append(body @ Rz.T + [c[0], c[1], rng.uniform(0.0, 0.1)])
    return np.stack(out)


def round_trip(gt: np.ndarray, grid: VoxelGrid, subvoxel: bool = True):
    heat, paf = make_targets(
        torch.tensor(gt[None], dtype=torch.float32), grid, sigma=grid.voxel_size, paf_radius=grid.voxel_size
    )
    return decode(torch.cat([heat, paf], 1)[0], grid, DecodeConfig(), subvoxel)


@pytest.mark.parametrize("n", [1, 5, 20])
def test_round_trip_15cm(n: int) -> None:
    rng = np.random.default_rng(n)
    # 20 people need a wider floor than the CPU grid's 4.8 m square to stand ~1 m apart
    grid = CPU_GRID if n < 20 else VoxelGrid((40, 40, 16), 0.15, (0.0, 0.0, 1.2))
    gt = people(n, rng, half=1.9 if n < 20 else 2.6)
    pred = round_trip(gt, grid)
    res = evaluate([pred], [gt])
    assert res["n_pred"] == n and res["missed"] == 0 and res["false"] == 0
    assert res["missing_joints"] == 0
    assert res["mpjpe"] < 0.015, res["mpjpe"]
    assert res["pcp"] == 1.0
    assert all(0 < p.score <= 1 for p in pred)


@pytest.mark.parametrize("n", [1, 5])
def test_round_trip_7_5cm_small_grid(n: int) -> None:
    rng = np.random.default_rng(10 + n)
    grid = VoxelGrid((48, 48, 28), 0.075, (0.0, 0.0, 1.0))  # 3.6 x 3.6 x 2.1 m
    gt = people(n, rng, half=1.5)
    pred = round_trip(gt, grid)
    res = evaluate([pred], [gt])
    assert res["n_pred"] == n and res["missed"] == 0 and res["missing_joints"] == 0
    assert res["mpjpe"] < 0.01, res["mpjpe"]


def test_subvoxel_beats_argmax() -> None:
    gt = people(5, np.random.default_rng(99), half=1.9)
    sub = evaluate([round_trip(gt, CPU_GRID, subvoxel=True)], [gt])["mpjpe"]
    arg = evaluate([round_trip(gt, CPU_GRID, subvoxel=False)], [gt])["mpjpe"]
    assert sub < 0.5 * arg, (sub, arg)  # argmax is off by ~ voxel / sqrt(12) per axis


def test_peaks_threshold_nms_and_weighted_mean() -> None:
    grid = VoxelGrid((12, 12, 12), 0.1, (0.0, 0.0, 0.0))
    pts = np.array([[0.03, -0.02, 0.011], [-0.31, 0.25, 0.2]])
    heat, _ = make_targets(torch.tensor(np.tile(pts[:, None], (1, 14, 1))[None]), grid, 0.1, 0.1)
    heat[0, 1] *= 0.25  # joint 1: both peaks under the 0.3 threshold
    peaks = find_peaks(heat[0], grid)
    assert len(peaks[1][0]) == 0 and len(peaks[0][0]) == 2
    got = peaks[0][0][np.argsort(peaks[0][0][:, 0])[::-1]]
    np.testing.assert_allclose(got, pts, atol=0.01)
    wide = find_peaks(heat[0], grid, DecodeConfig(nms_kernel=11))
    assert len(wide[0][0]) == 1  # one suppresses the other at this NMS size


def test_decoder_drops_small_fragments_and_bad_limbs() -> None:
    gt = people(2, np.random.default_rng(5), half=1.5)
    heat, paf = make_targets(torch.tensor(gt[None], dtype=torch.float32), CPU_GRID, 0.15, 0.15)
    vol = torch.cat([heat, paf], 1)[0]
    vol[14 : 14 + 3] = 0.0  # no neck-nose PAF
    vol[14 + 3 * 7 : 14 + 3 * 13] = 0.0  # no hip/leg PAFs: only neck and arms (7 joints) remain
    assert decode(vol, CPU_GRID) == []
    kept = decode(vol, CPU_GRID, DecodeConfig(min_joints=7, min_score=0.0))  # 7 of 14 score < 0.5
    assert len(kept) == 2 and all(p.num_joints == 7 for p in kept)
    assert np.isnan(kept[0].joints[8:]).all() and (kept[0].joint_scores[8:] == 0).all()
    assert np.isnan(kept[0].joints[1]).all() and np.isfinite(kept[0].joints[[0, 2, 7]]).all()


def test_metrics_assignment_pcp_and_counts() -> None:
    gt = people(3, np.random.default_rng(1), half=1.5)
    pred = gt[[2, 0]].copy()
    pred[0] += [0.02, 0.0, 0.0]  # 2 cm off
    pred[1, 4] = gt[0, 4] + [0.4, 0.0, 0.0]  # right wrist 40 cm off: forearm wrong
    pred[1, 9] = np.nan  # a missing knee
    m = match(pred, gt)
    assert sorted(m.pairs) == [(0, 2), (1, 0)] and m.missed == [1] and m.false == []
    res = evaluate([pred, np.zeros((0, 14, 3))], [gt, gt[:1]])
    assert res["missed"] == 2 and res["false"] == 0 and res["missing_joints"] == 1
    assert abs(res["pcp_per_part"]["head"] - 2 / 4) < 1e-9  # 2 of 4 GT people found
    assert res["pcp_per_part"]["lower_arm"] == pytest.approx(3 / 8)
    e = np.concatenate([np.full(14, 0.02), [0.4 if j == 4 else 0 for j in range(14) if j != 9]])
    assert res["mpjpe"] == pytest.approx(e.mean(), rel=1e-6)
    far = match(pred + 5.0, gt)
    assert far.pairs == [] and len(far.false) == 2


def test_sample_volume_trilinear() -> None:
    from light3dpose_ros.decode.skeletons import sample_volume

    grid = VoxelGrid((4, 5, 6), 0.2, (0.0, 0.0, 1.0))
    vol = torch.rand(2, 4, 5, 6)
    idx = np.array([[1, 2, 3], [0, 4, 5]])
    got = sample_volume(vol, grid, grid.index_to_world(idx))
    np.testing.assert_allclose(got, vol[:, idx[:, 0], idx[:, 1], idx[:, 2]].numpy(), atol=1e-6)
    mid = sample_volume(vol, grid, grid.index_to_world(np.array([[1.5, 2.0, 3.0]])))
    np.testing.assert_allclose(mid[:, 0], (0.5 * (vol[:, 1, 2, 3] + vol[:, 2, 2, 3])).numpy(), atol=1e-6)


def test_limb_trilinear_equals_grid_sample_on_own_channels() -> None:
    """skeletons.trilinear (each point on its own 3 channels) = grid_sample of those channels
    (align_corners=True, zeros beyond the grid), points inside, on the faces and outside."""
    import torch.nn.functional as F

    from light3dpose_ros.decode.skeletons import trilinear

    rng = np.random.default_rng(3)
    vol = rng.normal(size=(39, 5, 6, 4)).astype(np.float32)
    index = np.concatenate(
        [
            rng.uniform(-1.5, [5.5, 6.5, 4.5], (200, 3)),
            [[0, 0, 0], [4, 5, 3], [4.0, 2.5, 1.5], [-0.5, 3.0, 2.0]],
        ]
    )
    channel = 3 * rng.integers(0, 13, len(index))
    got = trilinear(vol, channel, index, 3)
    norm = torch.as_tensor(2 * index / (np.array(vol.shape[1:]) - 1) - 1, dtype=torch.float32)
    ref = F.grid_sample(
        torch.from_numpy(vol)[None],
        norm.flip(-1).reshape(1, 1, 1, -1, 3),
        mode="bilinear",
        padding_mode="zeros",
        align_corners=True,
    )[0, :, 0, 0]
    want = np.stack([ref[channel + c, np.arange(len(index))].numpy() for c in range(3)], 1)
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert np.abs(want).max() > 0.5 and np.all(got[-1] != 0) and np.all(want[-1] != 0)


def test_max_filter_equals_max_pool3d() -> None:
    import torch.nn.functional as F

    from light3dpose_ros.decode.peaks import max_filter

    heat = torch.rand(3, 7, 6, 5)
    for k in (1, 3, 5):
        ref = F.max_pool3d(heat[None], k, stride=1, padding=k // 2)[0]
        assert torch.equal(max_filter(heat, k), ref)


def test_decoder_on_noise_is_bounded_and_finds_nobody_real() -> None:
    """An untrained-looking output: thousands of local maxima; capped peaks, no crash."""
    torch.manual_seed(0)
    vol = torch.rand(53, 32, 32, 16)
    vol[14:] = vol[14:] * 2 - 1
    cfg = DecodeConfig(max_peaks=40)
    people_found = decode(vol, CPU_GRID, cfg)
    assert all(p.num_joints >= 8 for p in people_found)
    assert len(people_found) <= 40


def test_peak_voxels_equal_the_max_filter_definition() -> None:
    """The candidate check (voxels over the threshold against their neighbours) finds exactly
    the voxels equal to their neighbourhood's maximum (max_pool3d's rule, -inf beyond the
    faces), in row-major order, with plateaus, faces and every kernel size."""
    import torch.nn.functional as F

    from light3dpose_ros.decode.peaks import peak_voxels

    gen = torch.Generator().manual_seed(0)
    for trial in range(30):
        heat = torch.rand(4, 9, 8, 7, generator=gen)
        if trial % 3 == 0:
            heat = (heat * 3).round() / 3  # flat tops: ties
        if trial % 4 == 0:
            heat = heat * (torch.rand(heat.shape, generator=gen) > 0.9)  # sparse, like a net
        for threshold in (0.0, 0.3, 0.9):
            for k in (1, 3, 5):
                pooled = F.max_pool3d(heat[None], k, stride=1, padding=k // 2)[0]
                ref = torch.nonzero((heat == pooled) & (heat >= threshold)).numpy()
                np.testing.assert_array_equal(peak_voxels(heat.numpy(), threshold, k), ref)
