"""Unprojection equals a naive per-view, per-voxel reference built on the numpy Camera model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from light3dpose_ros.geometry import Camera, look_at
from light3dpose_ros.model.unproject import stack_cameras, unproject
from light3dpose_ros.model.voxels import CPU_GRID, PAPER_GRID, VoxelGrid


def make_rig(n: int, rng: np.random.Generator) -> list[Camera]:
    cams = []
    for i in range(n):
        ang = 2 * np.pi * i / n + rng.uniform(-0.3, 0.3)
        radius = rng.uniform(1.2, 4.0)  # some cameras stand inside the grid: voxels behind them
        eye = [radius * np.cos(ang), radius * np.sin(ang), rng.uniform(1.0, 3.0)]
        R, t = look_at(eye, [rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), 1.0])
        w, h = int(rng.choice([640, 720])), int(rng.choice([480, 400]))
        f = rng.uniform(350, 600)
        K = [[f, 0.0, w / 2 + rng.uniform(-9, 9)], [0, f * rng.uniform(0.98, 1.02), h / 2], [0, 0, 1]]
        dist = rng.normal(0, 0.02, 5) if i % 2 else np.zeros(5)
        cams.append(Camera(f"c{i}", np.array(K), dist, R, t, w, h))
    return cams


def naive(
    maps: np.ndarray, cams: list[Camera], A: np.ndarray, present: np.ndarray, points: np.ndarray
) -> np.ndarray:
    """Loop over views and voxels: bilinear sampling with border clamp, mean over seeing views."""
    C, h, w = maps.shape[1:]
    flat = points.reshape(-1, 3)
    total = np.zeros((C, len(flat)))
    count = np.zeros(len(flat))
    for v, cam in enumerate(cams):
        if not present[v]:
            continue
        uv, front = cam.project(flat)
        pc = cam.to_camera(flat)
        for n in range(len(flat)):
            if not front[n] or not cam.in_image(uv[n : n + 1])[0]:
                continue
            if (pc[n, 0] / pc[n, 2]) ** 2 + (pc[n, 1] / pc[n, 2]) ** 2 > cam.r2_limit:
                continue
            u, vv = np.linalg.solve(A[v][:, :2], uv[n] - A[v][:, 2])
            u, vv = np.clip(u, 0, w - 1), np.clip(vv, 0, h - 1)
            u0, v0 = int(np.floor(u)), int(np.floor(vv))
            u1, v1 = min(u0 + 1, w - 1), min(v0 + 1, h - 1)
            a, b = u - u0, vv - v0
            val = (
                (1 - a) * (1 - b) * maps[v, :, v0, u0]
                + a * (1 - b) * maps[v, :, v0, u1]
                + (1 - a) * b * maps[v, :, v1, u0]
                + a * b * maps[v, :, v1, u1]
            )
            total[:, n] += val
            count[n] += 1
    out = total / np.maximum(count, 1)
    return out.reshape(C, *points.shape[:-1])


def batch_tensors(cams: list[Camera], A: np.ndarray, dtype: torch.dtype) -> dict[str, torch.Tensor]:
    """The views' CameraTensors (the one builder) as keyword arguments of `unproject`."""
    return dict(vars(stack_cameras(cams, A, dtype=dtype)))


@pytest.mark.parametrize("n_views", [1, 3, 10])
def test_unproject_matches_naive_loop(n_views: int) -> None:
    rng = np.random.default_rng(n_views)
    cams = make_rig(n_views, rng)
    h, w = 47, 83  # non-square maps, neither matching the image aspect
    maps = rng.uniform(0, 1, (n_views, 3, h, w))
    # map -> image affine: stride ~8 with a padding offset, anisotropic
    A = np.stack([[[c.width / w, 0, 1.5], [0, c.height / h, -2.0]] for c in cams])
    present = np.ones(n_views, bool)
    if n_views > 2:
        present[1] = False
    grid = VoxelGrid((9, 7, 5), 0.55, (0.2, -0.1, 1.1))
    points = grid.centers(dtype=torch.float64)
    ref = naive(maps, cams, A, present, points.numpy())
    cam_t = batch_tensors(cams, A, torch.float64)
    out = unproject(
        torch.tensor(maps)[None],
        cam_t["K"],
        cam_t["dist"],
        cam_t["R"],
        cam_t["t"],
        cam_t["map_to_image"],
        cam_t["image_size"],
        torch.tensor(present)[None],
        points[None],
    )
    assert out.shape == (1, 3, 9, 7, 5)
    np.testing.assert_allclose(out[0].numpy(), ref, atol=1e-5)
    assert (ref == 0).all(axis=0).any() or n_views > 1  # one camera leaves voxels unseen
    assert np.abs(ref).sum() > 0


def test_unproject_batch_mask_float32_and_grad() -> None:
    """Two samples with different view subsets in one call equal two separate calls."""
    rng = np.random.default_rng(7)
    cams = make_rig(4, rng)
    h, w = 30, 40
    maps = torch.rand(2, 4, 2, h, w, requires_grad=True)
    A = np.stack([[[c.width / w, 0, 0], [0, c.height / h, 0]] for c in cams])
    t1 = batch_tensors(cams, A, torch.float32)
    cam = {k: v.expand(2, *v.shape[1:]) for k, v in t1.items()}
    mask = torch.tensor([[True, True, False, True], [False, True, True, False]])
    pts = CPU_GRID.centers()[::4, ::4, ::4][None]
    out = unproject(
        maps, cam["K"], cam["dist"], cam["R"], cam["t"], cam["map_to_image"], cam["image_size"], mask, pts
    )
    for b in range(2):
        keep = mask[b]
        sub = {k: v[b : b + 1, keep] for k, v in cam.items()}
        one = unproject(
            maps[b : b + 1, keep],
            sub["K"],
            sub["dist"],
            sub["R"],
            sub["t"],
            sub["map_to_image"],
            sub["image_size"],
            None,
            pts,
        )
        torch.testing.assert_close(out[b : b + 1], one, atol=1e-6, rtol=1e-5)
    out.sum().backward()
    assert maps.grad is not None and maps.grad[:, 2].abs().sum() > 0
    assert maps.grad[0, 2].abs().sum() == 0  # masked-out view gets no gradient


def test_named_grids() -> None:
    assert CPU_GRID.shape == (32, 32, 16) and CPU_GRID.voxel_size == 0.15
    assert PAPER_GRID.shape == (64, 64, 32) and PAPER_GRID.voxel_size == 0.075
    c = CPU_GRID.centers()
    assert c.shape == (32, 32, 16, 3)
    np.testing.assert_allclose(c.mean((0, 1, 2)).numpy(), CPU_GRID.center, atol=1e-5)
    np.testing.assert_allclose(c[0, 0, 0].numpy(), CPU_GRID.origin, atol=1e-6)
    idx = np.array([[1.5, 2.25, 3.0]])
    np.testing.assert_allclose(CPU_GRID.world_to_index(CPU_GRID.index_to_world(idx)), idx)
    assert c[1, 0, 0, 0] > c[0, 0, 0, 0] and c[0, 0, 1, 2] > c[0, 0, 0, 2]  # x then z up


def test_grid_for_space_takes_overrides_then_the_space_then_the_grid() -> None:
    from light3dpose_ros.calib.rig import Space
    from light3dpose_ros.config import GridConfig
    from light3dpose_ros.model.voxels import grid_for_space

    grid = GridConfig()
    assert grid_for_space(grid, None) == grid
    space = Space((1.0, 2.0, 1.0), (4.0, 4.0, 2.0))
    # a centre override keeps the space's size: 4 m / 0.15 m = 26.7 voxels -> 28, 2 m -> 16
    got = grid_for_space(grid, space, center=[0.0, 0.5, 1.0])
    assert got.center == (0.0, 0.5, 1.0) and got.shape == (28, 28, 16)
    got = grid_for_space(grid, space, size=[1.0, 1.0, 2.8])  # 6.7 -> 8, 18.7 -> 20
    assert got.center == (1.0, 2.0, 1.0) and got.shape == (8, 8, 20)
    with pytest.raises(ValueError, match="space size: expected 3 numbers in"):
        grid_for_space(grid, None, size=[1.0, -1.0, 1.0])
    got = grid_for_space(grid, None, size=[1.0, 1.0, 1.0], step=2)
    assert got.shape == (8, 8, 8) and got.center == grid.center
    assert grid == GridConfig()  # the input grid is not changed


def test_stack_cameras_project_a_hand_placed_point_and_bf16_maps() -> None:
    """A point placed at camera coordinates (0.2, -0.1, 2) projects with the stacked tensors to
    pixel (500 * 0.1 + 320, 500 * -0.05 + 240) = (370, 215), which a map of stride 16 offset by
    7.5 holds at ((370 - 7.5) / 16, (215 - 7.5) / 16)."""
    from light3dpose_ros.geometry import visibility_torch
    from light3dpose_ros.model.unproject import image_to_map, unproject_views

    R, t = look_at([1.0, -3.0, 1.5], [0.0, 0.0, 1.0])
    one = Camera("c", np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]), np.zeros(5), R, t, 640, 480)
    X = R.T @ (np.array([0.2, -0.1, 2.0]) - t)
    stacked = stack_cameras([one], [np.array([[16.0, 0, 7.5], [0, 16.0, 7.5]])])
    assert stacked.image_size.tolist() == [[[640.0, 480.0]]]
    uv, seen = visibility_torch(
        torch.tensor(X, dtype=torch.float32)[None, None, None],
        stacked.K,
        stacked.dist,
        stacked.R,
        stacked.t,
        stacked.image_size,
    )
    torch.testing.assert_close(uv[0, 0, 0], torch.tensor([370.0, 215.0]))
    assert seen.item()
    torch.testing.assert_close(
        image_to_map(uv[0, 0], stacked.map_to_image[0, 0]), torch.tensor([[362.5 / 16, 207.5 / 16]])
    )
    rng = np.random.default_rng(2)
    cams = make_rig(3, rng)
    h, w = 30, 40
    A = [np.array([[c.width / w, 0, 0], [0, c.height / h, 0]]) for c in cams]
    cam = stack_cameras(cams, A)
    maps = torch.rand(1, 3, 4, h, w)
    pts = CPU_GRID.centers()[::4, ::4, ::4][None]
    full = unproject_views(maps, cam, pts)
    half = unproject_views(maps.bfloat16(), cam, pts)
    assert half.dtype == torch.bfloat16
    assert (half.float() - full).abs().max() < 0.02  # only the maps' own bf16 rounding


def test_r2_limit_matches_camera_and_hides_folded_points() -> None:
    from light3dpose_ros.geometry import r2_limit_torch, visibility_torch

    rng = np.random.default_rng(5)
    cams = make_rig(3, rng)
    t = batch_tensors(cams, np.zeros((3, 2, 3)), torch.float64)
    np.testing.assert_allclose(
        r2_limit_torch(t["K"], t["image_size"])[0].numpy(), [c.r2_limit for c in cams], rtol=1e-12
    )
    # A strong barrel lens folds points far off-axis back into the image: they must not count.
    R, tr = look_at([0, 0, 0], [1, 0, 0])
    cam = Camera(
        "fish",
        np.array([[300.0, 0, 320], [0, 300.0, 240], [0, 0, 1]]),
        np.array([-0.2, 0, 0, 0, 0]),
        R,
        tr,
        640,
        480,
    )
    far = np.array([[1.0, -2.3, 0.0], [1.0, 0.0, -2.3]])  # 66 degrees off-axis: r2 5.3 > 4.0
    uv, front = cam.project(far)
    assert front.all() and cam.in_image(uv).all()  # the polynomial folds them into the image
    ct = batch_tensors([cam], np.zeros((1, 2, 3)), torch.float64)
    near = np.array([[1.0, 0.3, 0.2]])
    _, seen = visibility_torch(
        torch.tensor(np.concatenate([far, near]))[None, None],
        ct["K"],
        ct["dist"],
        ct["R"],
        ct["t"],
        ct["image_size"],
    )
    assert seen[0, 0].tolist() == [False, False, True]
