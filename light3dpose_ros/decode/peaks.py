"""The paper's sub-voxel joint detector (section 3.3.2), vectorized over all peaks.

Per joint heatmap H: P(x) = [max over N(x) of H == H(x)] (max-pool local-maximum suppression,
`nms_kernel` voxels per side), peaks with H(x) >= threshold (0.3) are kept, and each peak is moved
to the H-weighted mean of the voxel positions in the `window`^3 neighbourhood around it (5x5x5,
the paper's choice). Negative network outputs get zero weight. Near the grid's faces the window
shrinks symmetrically per axis (radius = min(window // 2, distance to the face)) so that it stays
centred on the peak: a one-sided window would pull a joint near a face (ankles near the floor)
inwards by about half a voxel.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from ..config import DecodeConfig
from ..model.voxels import VoxelGrid

Peaks = list[tuple[np.ndarray, np.ndarray]]
"""Per joint type: (world positions (n, 3), scores (n,)), strongest first."""


def _offsets(window: int, device: torch.device) -> torch.Tensor:
    r = torch.arange(window, device=device) - window // 2
    return torch.stack(torch.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)  # (W^3, 3)


def peak_voxels(heat: torch.Tensor, threshold: float, nms_kernel: int) -> torch.Tensor:
    """Local maxima of heat (J, X, Y, Z) at or above threshold -> (n, 4) [joint, ix, iy, iz]."""
    if nms_kernel % 2 != 1:
        raise ValueError(f"nms_kernel must be odd, got {nms_kernel}")
    return torch.nonzero((heat == max_filter(heat, nms_kernel)) & (heat >= threshold))


def max_filter(heat: torch.Tensor, kernel: int) -> torch.Tensor:
    """Max over the kernel^3 neighbourhood of each voxel of (J, X, Y, Z), -inf beyond the faces;
    equal to max_pool3d(stride 1, 'same'), done separably (3 (k - 1) maxima instead of k^3:
    CPU max_pool3d is the decoder's slowest step otherwise)."""
    r = kernel // 2
    out = heat
    for dim in (1, 2, 3):
        n = out.shape[dim]
        pad = [0, 0] * (3 - dim) + [r, r]
        padded = F.pad(out, pad, value=float("-inf"))
        acc = padded.narrow(dim, 0, n)
        for k in range(1, 2 * r + 1):
            acc = torch.maximum(acc, padded.narrow(dim, k, n))
        out = acc
    return out


def refine(heat: torch.Tensor, idx: torch.Tensor, window: int) -> torch.Tensor:
    """Heatmap-weighted mean voxel index (n, 3) float over the window around each peak."""
    if window % 2 != 1:
        raise ValueError(f"window must be odd, got {window}")
    dims = torch.tensor(heat.shape[1:], device=heat.device)
    off = _offsets(window, heat.device)                                # (W^3, 3)
    nb = idx[:, None, 1:] + off                                        # (n, W^3, 3)
    radius = torch.minimum(idx[:, 1:], dims - 1 - idx[:, 1:]).clamp_max(window // 2)
    inside = (off.abs() <= radius[:, None]).all(-1)                    # (n, W^3) centred window
    nbc = torch.minimum(nb.clamp_min(0), dims - 1)
    w = heat[idx[:, None, 0], nbc[..., 0], nbc[..., 1], nbc[..., 2]].clamp_min(0) * inside
    w = w.double()
    total = w.sum(1, keepdim=True)
    mean = (w[..., None] * nb.double()).sum(1) / total.clamp_min(1e-12)
    return torch.where(total > 0, mean, idx[:, 1:].double())


def find_peaks(heat: torch.Tensor, grid: VoxelGrid, cfg: DecodeConfig | None = None,
               subvoxel: bool = True) -> Peaks:
    """Heatmaps (J, X, Y, Z) -> per joint (world xyz (n, 3), scores (n,)), strongest first.
    `subvoxel=False` gives plain voxel centres (the paper's ablation baseline)."""
    cfg = cfg or DecodeConfig()
    heat = heat.detach().float()
    idx = peak_voxels(heat, cfg.peak_threshold, cfg.nms_kernel)
    heights = heat[idx[:, 0], idx[:, 1], idx[:, 2], idx[:, 3]]
    pos = refine(heat, idx, cfg.window) if subvoxel else idx[:, 1:].double()
    world = grid.index_to_world(pos.cpu().numpy())
    joint, scores = idx[:, 0].cpu().numpy(), heights.cpu().numpy().astype(np.float64)
    vox = idx[:, 1:].cpu().numpy()
    out: Peaks = []
    for j in range(heat.shape[0]):
        sel = np.nonzero(joint == j)[0]
        sel = sel[np.argsort(-scores[sel], kind="stable")]
        sel = sel[_break_plateaus(vox[sel], cfg.nms_kernel // 2)]
        out.append((world[sel].reshape(-1, 3), scores[sel]))
    return out


def _break_plateaus(vox: np.ndarray, radius: int) -> np.ndarray:
    """Keep-mask over local maxima (already ordered): two maxima within the NMS radius can only
    tie (a flat top, e.g. a joint exactly between voxels); keep the first of each such group."""
    if len(vox) < 2:
        return np.ones(len(vox), bool)
    near = np.abs(vox[:, None] - vox[None]).max(-1) <= radius         # (n, n) Chebyshev
    return ~np.triu(near, 1).any(0)
