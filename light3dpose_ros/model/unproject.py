"""Unprojection: 2D maps of all views -> one 3D feature volume (the paper's section 3.2).

U(voxel) = mean, over the views that see the voxel, of R_i(P_i(voxel)). A view sees a voxel by
the visibility rule of geometry.py (`visibility_torch`: in front of the camera, within its
distortion trust radius, its pixel inside the image). A voxel that no view sees is zero.

Sampling convention: map pixel (u, v) has its centre at integer coordinates (the map contract);
`grid_sample(align_corners=False)` puts the centre of pixel u at normalized (2u + 1) / w - 1, so
x is normalized by the map width and y by the map height (correct for non-square maps).
Samples beyond the map's outer pixel centres take the border value (the maps are padded by
replicating PAD = 2 border pixels; farther out, which happens only if a map does not cover its
image, they fade to 0): the visibility test above decides which views count. Unseen samples are
sent far off the map so that grid_sample returns 0 for them and the views sum directly.

Everything is batched over samples and views (one grid_sample call), differentiable w.r.t. the
maps, and runs on any device. Geometry and sampling run in float32 (float64 for float64 maps);
the result has the maps' dtype (bf16 maps give a bf16 volume, not bf16 projections).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from ..geometry import Camera, visibility_torch

PAD = 2  # map pixels of replicate padding: the border rule holds up to PAD pixels off the map


def image_to_map(uv: torch.Tensor, map_to_image: torch.Tensor) -> torch.Tensor:
    """Image pixels (..., N, 2) -> map pixels (..., N, 2) by inverting A (..., 2, 3)."""
    A = map_to_image[..., :2]
    b = map_to_image[..., 2]
    return torch.einsum("...ij,...nj->...ni", torch.linalg.inv(A), uv - b.unsqueeze(-2))


def map_grid(
    points: torch.Tensor,
    K: torch.Tensor,
    dist: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
    map_to_image: torch.Tensor,
    image_size: torch.Tensor,
    map_hw: tuple[int, int],
    view_mask: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """grid_sample coordinates of world points (B|1, 1, N, 3) in maps padded by PAD.

    Returns the normalized grid (B, V, N, 2) for maps of map_hw = (h, w) padded by PAD on every
    side (`pad_maps`), unseen points sent far off the map (grid_sample gives 0 there), and the
    (B, V, N) bool mask of the points each view sees (view_mask (B, V): False = view absent).
    """
    h, w = map_hw
    uv, seen = visibility_torch(points, K, dist, R, t, image_size)  # (B, V, N, 2), (B, V, N)
    if view_mask is not None:
        seen = seen & view_mask.to(torch.bool).unsqueeze(-1)
    m = image_to_map(uv, map_to_image) + PAD  # padded map px
    m = torch.where(seen.unsqueeze(-1), m, torch.full_like(m, -1e4))  # unseen: far out -> 0
    scale = torch.tensor([w + 2 * PAD, h + 2 * PAD], dtype=m.dtype, device=m.device)
    return (2.0 * m + 1.0) / scale - 1.0, seen  # align_corners=False


def pad_maps(maps: torch.Tensor) -> torch.Tensor:
    """(N, C, h, w) -> (N, C, h + 2 PAD, w + 2 PAD), border pixels replicated."""
    return F.pad(maps, (PAD, PAD, PAD, PAD), mode="replicate")


def unproject(
    maps: torch.Tensor,
    K: torch.Tensor,
    dist: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
    map_to_image: torch.Tensor,
    image_size: torch.Tensor,
    view_mask: torch.Tensor | None,
    points: torch.Tensor,
) -> torch.Tensor:
    """Mean over the seeing views of the maps sampled at each voxel's projection.

    maps (B, V, C, h, w); K (B, V, 3, 3); dist (B, V, 5); R (B, V, 3, 3); t (B, V, 3) world ->
    camera; map_to_image (B, V, 2, 3); image_size (B, V, 2) [width, height] in image pixels;
    view_mask (B, V) bool (False = view absent in that sample; None = all present);
    points (B or 1, Qx, Qy, Qz, 3) world voxel centres. Returns (B, C, Qx, Qy, Qz).
    """
    B, V, C, h, w = maps.shape
    grid_shape = points.shape[1:-1]
    out_dtype = maps.dtype
    dtype = torch.float64 if maps.dtype == torch.float64 else torch.float32  # geometry precision
    maps = maps.to(dtype)
    pts = points.reshape(points.shape[0], 1, -1, 3).to(dtype)  # (B|1, 1, N, 3)
    K, dist, R, t, map_to_image, image_size = (x.to(dtype) for x in (K, dist, R, t, map_to_image, image_size))
    grid, seen = map_grid(
        pts, K, dist, R, t, map_to_image, image_size, (h, w), view_mask
    )  # (B, V, N, 2), (B, V, N)
    padded = pad_maps(maps.reshape(B * V, C, h, w))
    sampled = F.grid_sample(
        padded, grid.reshape(B * V, 1, -1, 2), mode="bilinear", padding_mode="zeros", align_corners=False
    )
    total = sampled.reshape(B, V, C, -1).sum(1)  # (B, C, N)
    count = seen.to(dtype).sum(1, keepdim=True).clamp_min(1.0)  # (B, 1, N)
    return (total / count).reshape(B, C, *grid_shape).to(out_dtype)


@dataclass(frozen=True)
class CameraTensors:
    """The views' cameras as tensors, batch first (what unprojection and refinement sample
    with); built by `stack_cameras`."""

    K: torch.Tensor  # (B, V, 3, 3)
    dist: torch.Tensor  # (B, V, 5)
    R: torch.Tensor  # (B, V, 3, 3)
    t: torch.Tensor  # (B, V, 3)
    map_to_image: torch.Tensor  # (B, V, 2, 3)
    image_size: torch.Tensor  # (B, V, 2) [width, height]


def stack_cameras(
    cameras: Sequence[Camera],
    map_to_image: Sequence[np.ndarray] | np.ndarray,
    device: Any = "cpu",
    dtype: torch.dtype = torch.float32,
) -> CameraTensors:
    """The CameraTensors of V views, batch of 1 (the values rounded once from float64)."""
    A = np.asarray(map_to_image, dtype=np.float64).reshape(len(cameras), 2, 3)

    def t(x: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(x, dtype=np.float64), dtype=dtype, device=device)[None]

    return CameraTensors(
        K=t([c.K for c in cameras]),
        dist=t([c.dist for c in cameras]),
        R=t([c.R for c in cameras]),
        t=t([c.t for c in cameras]),
        map_to_image=t(A),
        image_size=t([[c.width, c.height] for c in cameras]),
    )


def unproject_views(
    maps: torch.Tensor, cameras: CameraTensors, points: torch.Tensor, view_mask: torch.Tensor | None = None
) -> torch.Tensor:
    """`unproject` with the views' CameraTensors, as the estimator batches them."""
    return unproject(
        maps,
        cameras.K,
        cameras.dist,
        cameras.R,
        cameras.t,
        cameras.map_to_image,
        cameras.image_size,
        view_mask,
        points,
    )
