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


def _offsets(window: int) -> np.ndarray:
    r = np.arange(window) - window // 2
    return np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)  # (W^3, 3)


class _Padded:
    """Heatmaps (J, X, Y, Z) padded by r voxels of -inf on every spatial face, flattened: the
    neighbourhood of any voxel within r is then a fixed set of linear offsets (no bounds
    checks, one gather; the padding never passes a threshold and weighs 0 once clamped)."""

    def __init__(self, heat: np.ndarray, r: int) -> None:
        J, X, Y, Z = heat.shape
        self.grid = np.full((J, X + 2 * r, Y + 2 * r, Z + 2 * r), -np.inf, dtype=np.float32)
        self.grid[:, r:r + X, r:r + Y, r:r + Z] = heat
        self.flat, self.r = self.grid.reshape(-1), r
        self.strides = np.array(self.grid.strides) // self.grid.itemsize

    def offsets(self, window: int) -> np.ndarray:
        """Linear offsets (window^3,) of the `_offsets` neighbourhood (window // 2 <= r)."""
        return _offsets(window) @ self.strides[1:]

    def linear(self, idx: np.ndarray) -> np.ndarray:
        """Voxels (n, 4) [joint, ix, iy, iz] -> their linear indices (n,) in the padded grid."""
        return (idx + np.array([0, self.r, self.r, self.r])) @ self.strides

    def voxels(self, flat: np.ndarray) -> np.ndarray:
        """Linear indices (n,) in the padded grid -> voxels (n, 4) [joint, ix, iy, iz]."""
        idx = np.stack(np.unravel_index(flat, self.grid.shape), 1)
        return idx - np.array([0, self.r, self.r, self.r])


def peak_voxels(heat: np.ndarray, threshold: float, nms_kernel: int,
                padded: _Padded | None = None) -> np.ndarray:
    """Local maxima of heat (J, X, Y, Z) at or above threshold -> (n, 4) [joint, ix, iy, iz],
    row-major order: voxels equal to the maximum of their nms_kernel^3 neighbourhood (-inf
    beyond the faces).

    Only voxels at or above the threshold can be peaks, and on a trained network's output they
    are a few per cent of the grid: those are compared with their neighbours directly (one
    gather from the grid padded with -inf); the whole grid is max-filtered only when most of it
    passes the threshold."""
    if nms_kernel % 2 != 1:
        raise ValueError(f"nms_kernel must be odd, got {nms_kernel}")
    pad = padded if padded is not None and padded.r >= nms_kernel // 2 \
        else _Padded(heat, nms_kernel // 2)
    cand = np.flatnonzero(pad.flat >= threshold) if threshold > -np.inf else None
    if cand is None or len(cand) * nms_kernel ** 3 > 2 * heat.size:  # dense: filter the grid
        t = torch.from_numpy(np.ascontiguousarray(heat, dtype=np.float32))
        return torch.nonzero((t == max_filter(t, nms_kernel)) & (t >= threshold)).numpy()
    if nms_kernel > 1 and len(cand):
        around = pad.flat[pad.offsets(nms_kernel)[:, None] + cand]     # (k^3, n)
        cand = cand[around.max(0) == pad.flat[cand]]
    return pad.voxels(cand)


def max_filter(heat: torch.Tensor, kernel: int) -> torch.Tensor:
    """Max over the kernel^3 neighbourhood of each voxel of (J, X, Y, Z), -inf beyond the faces;
    equal to max_pool3d(stride 1, 'same'), done separably (3 (k - 1) maxima instead of k^3:
    CPU max_pool3d is slow). Used when most of the grid passes the peak threshold."""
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


def refine(heat: np.ndarray, idx: np.ndarray, window: int, padded: _Padded | None = None
           ) -> np.ndarray:
    """Heatmap-weighted mean voxel index (n, 3) float64 over the window around each peak."""
    if window % 2 != 1:
        raise ValueError(f"window must be odd, got {window}")
    if len(idx) == 0:                      # no peak (e.g. views that see nobody)
        return np.zeros((0, 3))
    r = window // 2
    pad = padded if padded is not None and padded.r >= r else _Padded(heat, r)
    dims = np.array(heat.shape[1:])
    radius = np.minimum(np.minimum(idx[:, 1:], dims - 1 - idx[:, 1:]), r)   # (n, 3)
    ok = np.abs(np.arange(-r, r + 1))[None, None] <= radius[:, :, None]  # (n, 3, W) centred
    centred = ok[:, 0, :, None, None] & ok[:, 1, None, :, None] & ok[:, 2, None, None, :]
    values = pad.flat[pad.linear(idx)[:, None] + pad.offsets(window)]  # (n, W^3)
    w = (np.maximum(values, 0) * centred.reshape(len(idx), -1)).astype(np.float64)
    total = w.sum(1, keepdims=True)
    mean = idx[:, 1:] + (w @ _offsets(window)) / np.maximum(total, 1e-12)
    return np.where(total > 0, mean, idx[:, 1:].astype(np.float64))


def find_peaks(heat: torch.Tensor, grid: VoxelGrid, cfg: DecodeConfig | None = None,
               subvoxel: bool = True) -> Peaks:
    """Heatmaps (J, X, Y, Z) -> per joint (world xyz (n, 3), scores (n,)), strongest first.
    `subvoxel=False` gives plain voxel centres (the paper's ablation baseline)."""
    cfg = cfg or DecodeConfig()
    h = heat.detach().float().cpu().numpy()                            # any strides
    padded = _Padded(h, max(cfg.nms_kernel // 2, cfg.window // 2 if subvoxel else 0))
    idx = peak_voxels(h, cfg.peak_threshold, cfg.nms_kernel, padded)
    scores = padded.flat[padded.linear(idx)].astype(np.float64)
    pos = refine(h, idx, cfg.window, padded) if subvoxel else idx[:, 1:].astype(np.float64)
    world = grid.index_to_world(pos)
    joint = idx[:, 0]
    order = np.lexsort((-scores, joint))              # by joint, strongest first, ties in order
    order = order[_break_plateaus(joint[order], idx[order, 1:], cfg.nms_kernel // 2)]
    cuts = np.searchsorted(joint[order], np.arange(1, heat.shape[0]))
    return [(world[sel].reshape(-1, 3), scores[sel]) for sel in np.split(order, cuts)]


def _break_plateaus(joint: np.ndarray, vox: np.ndarray, radius: int) -> np.ndarray:
    """Keep-mask over local maxima (ordered by joint, then score): two maxima of one joint
    within the NMS radius can only tie (a flat top, e.g. a joint exactly between voxels); keep
    the first of each such group. All at once (or joint by joint when there are very many)."""
    keep = np.ones(len(vox), bool)
    if len(vox) < 2:
        return keep
    if len(vox) <= 2048:
        blocks = [(0, len(vox))]
    else:
        starts = np.flatnonzero(np.r_[True, joint[1:] != joint[:-1]])
        blocks = list(zip(starts, np.r_[starts[1:], len(vox)]))
    for a, b in blocks:
        v, j = vox[a:b], joint[a:b]
        near = j[:, None] == j[None]
        for axis in range(3):                                          # Chebyshev <= radius
            near &= np.abs(v[:, None, axis] - v[None, :, axis]) <= radius
        keep[a:b] = ~np.triu(near, 1).any(0)
    return keep
