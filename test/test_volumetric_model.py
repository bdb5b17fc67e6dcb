"""Features, V2V, the volumetric net + checkpoint, 3D targets and losses."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import fit_volumetric_net

from light3dpose_ros.layout import CMU14_LIMBS
from light3dpose_ros.model.features import num_features, view_features
from light3dpose_ros.model.targets import make_targets, volumetric_loss, volumetric_loss_terms
from light3dpose_ros.model.v2v import V2V
from light3dpose_ros.model.volumetric import (
    CheckpointError,
    VolumetricConfig,
    VolumetricNet,
    load_checkpoint,
    save_checkpoint,
)
from light3dpose_ros.model.voxels import VoxelGrid


def test_view_features_paf3d_lifts_with_camera_axes() -> None:
    B, V, h, w = 1, 2, 3, 5
    heat = torch.rand(B, V, 14, h, w)
    paf = torch.rand(B, V, 13, 2, h, w)
    R = torch.linalg.qr(torch.randn(B, V, 3, 3))[0]
    f = view_features(heat, paf, R, "paf3d")
    assert f.shape == (B, V, num_features("paf3d"), h, w) == (1, 2, 53, 3, 5)
    assert torch.equal(f[:, :, :14], heat)
    l, v = 4, 1
    expect = paf[0, v, l, 0, 1, 2] * R[0, v, 0] + paf[0, v, l, 1, 1, 2] * R[0, v, 1]
    torch.testing.assert_close(f[0, v, 14 + 3 * l : 17 + 3 * l, 1, 2], expect)
    assert view_features(heat, paf, R, "pafmag").shape[2] == num_features("pafmag") == 27
    assert view_features(heat, paf, None, "heat").shape[2] == 14
    with pytest.raises(ValueError, match="unknown feature mode"):
        view_features(heat, paf, R, "nope")


@pytest.mark.parametrize("width", [32, 64])
def test_v2v_shapes_and_divisibility(width: int) -> None:
    net = V2V(5, 7, width=width).eval()
    with torch.no_grad():
        assert net(torch.rand(1, 5, 8, 4, 12)).shape == (1, 7, 8, 4, 12)
    with pytest.raises(ValueError, match="divisible by 4"):
        net(torch.rand(1, 5, 8, 6, 8))
    small = V2V(5, 7, width=width, depth=3, front_kernel=3).eval()
    first_conv = next(m for m in small.front.modules() if isinstance(m, torch.nn.Conv3d))
    assert first_conv.kernel_size == (3, 3, 3) and small.total_pooling == 8
    with torch.no_grad():
        assert small(torch.rand(1, 5, 8, 8, 16)).shape == (1, 7, 8, 8, 16)


def test_volumetric_net_starts_as_identity_and_checkpoint_roundtrip(tmp_path) -> None:
    cfg = VolumetricConfig(v2v_width=8)
    assert cfg.in_channels == cfg.out_channels == 53
    net = VolumetricNet(cfg).eval()
    x = torch.rand(2, 53, 8, 8, 4)
    with torch.no_grad():
        torch.testing.assert_close(net(x), x)
        heat, paf = net.split(net(x))
    assert heat.shape == (2, 14, 8, 8, 4) and paf.shape == (2, 13, 3, 8, 8, 4)
    with torch.no_grad():  # perturb so the round trip checks real weights
        net.v2v.head.weight.normal_()
    path = tmp_path / "vol.pt"
    save_checkpoint(path, net, cfg, {"step": 12})
    net2, cfg2, extra = load_checkpoint(path, "cpu")
    assert cfg2 == cfg and extra == {"step": 12}
    with torch.no_grad():
        torch.testing.assert_close(net2.eval()(x), net(x))
    other = VolumetricNet(VolumetricConfig(v2v_width=16))
    save_checkpoint(path, other, cfg)  # config says width 8, weights are width 16
    with pytest.raises(CheckpointError, match="wrong shape"):
        load_checkpoint(path)
    learned = VolumetricNet(VolumetricConfig(feature_mode="learned", in_channels=32, v2v_width=8))
    assert learned.skip is None


def naive_targets(joints: np.ndarray, pts: np.ndarray, sigma: float, radius: float):
    P = joints.shape[0]
    flat = pts.reshape(-1, 3)
    heat = np.zeros((14, len(flat)))
    paf = np.zeros((13, 3, len(flat)))
    cnt = np.zeros((13, len(flat)))
    for p in range(P):
        for j in range(14):
            if np.isfinite(joints[p, j]).all():
                g = np.exp(-((flat - joints[p, j]) ** 2).sum(1) / (2 * sigma**2))
                heat[j] = np.maximum(heat[j], g)
        for l, (a, b) in enumerate(CMU14_LIMBS):
            A, Bj = joints[p, a], joints[p, b]
            if not (np.isfinite(A).all() and np.isfinite(Bj).all()):
                continue
            L = np.linalg.norm(Bj - A)
            u = (Bj - A) / L
            for n, x in enumerate(flat):
                s = (x - A) @ u
                if -radius <= s <= L + radius and np.sum((x - A) ** 2) - s * s <= radius**2:
                    paf[l, :, n] += u
                    cnt[l, n] += 1
    paf /= np.maximum(cnt, 1)[:, None]
    return heat, paf.reshape(39, -1)


def test_targets_match_naive_construction() -> None:
    rng = np.random.default_rng(3)
    grid = VoxelGrid((10, 8, 12), 0.15, (0.0, 0.0, 1.0))
    base = rng.uniform(-0.3, 0.3, (14, 3)) + np.array([0, 0, 1.0])
    other = base[::-1] + rng.uniform(-0.05, 0.05, (14, 3))  # same place, other limb directions
    joints = np.stack([base, other, np.full((14, 3), np.nan)])  # overlapping + a padded person
    joints[1, 4] = np.nan  # a missing wrist: no Gaussian, no forearm limb
    heat, paf = make_targets(torch.tensor(joints)[None], grid, 0.15, 0.1)
    ref_h, ref_p = naive_targets(joints, grid.centers(dtype=torch.float64).numpy(), 0.15, 0.1)
    np.testing.assert_allclose(heat[0].reshape(14, -1).numpy(), ref_h, atol=1e-9)
    np.testing.assert_allclose(paf[0].reshape(39, -1).numpy(), ref_p, atol=1e-9)
    assert heat.max() > 0.5 and (paf.abs().sum(1) > 0).sum() > 10
    overlap = (paf[0].reshape(13, 3, -1).norm(dim=1) < 0.999) & (paf[0].reshape(13, 3, -1).norm(dim=1) > 0.01)
    assert overlap.any()  # averaged, non-unit vectors where the two people's limbs overlap


def test_losses() -> None:
    target = torch.zeros(1, 53, 4, 4, 4)
    target[0, 3, 1, 1, 1] = 1.0
    target[0, 14:17, 2, 2, 2] = torch.tensor([0.0, 0.6, 0.8])
    zero = torch.zeros_like(target)
    assert volumetric_loss(target, target) == 0
    for kind in ("smoothl1", "l1", "l2"):
        assert volumetric_loss(zero, target, kind=kind) > 0
    t0 = volumetric_loss_terms(zero, target, fg_weight=0.0)
    t1 = volumetric_loss_terms(zero, target, fg_weight=10.0)
    assert t1["heat"] > 5 * t0["heat"]  # foreground weighting raises the missed-peak cost
    both = volumetric_loss(zero, (target[:, :14], target[:, 14:]), heat_weight_ratio=3.0)
    torch.testing.assert_close(both, 3 * t1["heat"] + t1["paf"])
    with pytest.raises(ValueError, match="unknown loss kind"):
        volumetric_loss(zero, target, kind="huber")


def test_training_steps_reduce_loss_from_identity_start() -> None:
    """Gradients flow through the zero-initialised head: a few Adam steps lower the loss."""
    torch.manual_seed(0)
    grid = VoxelGrid((8, 8, 8), 0.3, (0.0, 0.0, 1.0))
    joints = torch.tensor(
        np.random.default_rng(0).uniform(-0.8, 0.8, (1, 1, 14, 3)) + np.array([0, 0, 1.0]),
        dtype=torch.float32,
    )
    heat, paf = make_targets(joints, grid, 0.3, 0.3)
    target = torch.cat([heat, paf], 1)
    x = 0.5 * target + 0.1 * torch.rand_like(target)  # a blurred "vote" of the truth
    net, losses = fit_volumetric_net(x, target, 6)
    assert net.v2v.head.weight.abs().sum() > 0
    assert losses[-1] < 0.9 * losses[0], losses


def test_targets_per_sample_grids_equal_separate_calls() -> None:
    rng = np.random.default_rng(4)
    joints = torch.tensor(rng.uniform(-0.5, 0.5, (2, 3, 14, 3)) + np.array([0, 0, 1.0]), dtype=torch.float32)
    joints[1, 2] = float("nan")
    g0 = VoxelGrid((8, 8, 8), 0.15, (0.0, 0.0, 1.0))
    g1 = g0.with_center((0.1, -0.2, 1.1))
    pts = torch.stack([g0.centers(), g1.centers()])
    heat, paf = make_targets(joints, pts, 0.15, 0.15)
    for b, g in enumerate((g0, g1)):
        h1, p1 = make_targets(joints[b : b + 1], g, 0.15, 0.15)
        torch.testing.assert_close(heat[b : b + 1], h1)
        torch.testing.assert_close(paf[b : b + 1], p1)
    with pytest.raises(ValueError, match="points must be"):
        make_targets(joints, torch.zeros(3, 8, 8, 8, 3), 0.15, 0.15)


def test_a_front_padded_to_7_computes_the_same_and_crops_back_exactly() -> None:
    """with_front_kernel: a 3^3 front zero-padded to 7^3 gives the same output everywhere
    (borders included); cropping it back to 3^3 returns the original weights."""
    from light3dpose_ros.model.volumetric import with_front_kernel

    torch.manual_seed(0)
    net3 = VolumetricNet(VolumetricConfig(v2v_width=8, v2v_front_kernel=3)).eval()
    net7 = with_front_kernel(net3, 7).eval()
    assert net7.cfg.v2v_front_kernel == 7 and net7.v2v.front_conv.weight.shape[-1] == 7
    x = torch.randn(1, net3.cfg.in_channels, 8, 8, 8)
    with torch.inference_mode():
        torch.testing.assert_close(net7(x), net3(x), atol=1e-5, rtol=1e-5)
    back = with_front_kernel(net7, 3).state_dict()
    for key, value in net3.state_dict().items():
        assert torch.equal(back[key], value), key


def test_a_cropped_front_keeps_its_response_to_a_constant_input() -> None:
    from light3dpose_ros.model.volumetric import with_front_kernel

    torch.manual_seed(1)
    net7 = VolumetricNet(VolumetricConfig(v2v_width=8)).eval()
    with torch.no_grad():  # filters whose centre carries much of their sum
        w = net7.v2v.front_conv.weight
        w.abs_()
        w *= 0.1
        w[..., 2:5, 2:5, 2:5] *= 10.0
    net3 = with_front_kernel(net7, 3).eval()
    assert net3.v2v.front_conv.weight.shape[-1] == 3
    x = torch.full((1, net7.cfg.in_channels, 8, 8, 8), 0.5)
    with torch.inference_mode():
        a, b = net7.v2v.front_conv(x), net3.v2v.front_conv(x)
    torch.testing.assert_close(b[..., 3:5, 3:5, 3:5], a[..., 3:5, 3:5, 3:5], atol=1e-4, rtol=1e-4)
