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

from functools import lru_cache

import numpy as np
import torch
import torch.nn.functional as F

from ..config import DecodeConfig
from ..model.voxels import VoxelGrid

Peaks = list[tuple[np.ndarray, np.ndarray]]
"""Per joint type: (world positions (n, 3), scores (n,)), strongest first."""


@lru_cache(maxsize=8)
def _offsets(window: int) -> np.ndarray:
    r = np.arange(window) - window // 2
    out = np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)  # (W^3, 3)
    out.flags.writeable = False
    return out


@lru_cache(maxsize=16)
def _linear_offsets(window: int, Y: int, Z: int) -> np.ndarray:
    """`_offsets` as linear offsets (W^3, 1) in a grid of Y x Z columns."""
    out = (_offsets(window) @ np.array([Y * Z, Z, 1]))[:, None]
    out.flags.writeable = False
    return out


class _Grid:
    """Heatmaps (J, X, Y, Z) as one flat array whose neighbourhoods are gathered at indices
    clipped to the grid: a clipped neighbour lies between the voxel and the one beyond the face,
    so it is inside the neighbourhood too, and the maximum over the clipped neighbourhood is the
    maximum over its voxels inside the grid (no padded copy of the whole grid to build)."""

    def __init__(self, heat: np.ndarray) -> None:
        self.heat = np.ascontiguousarray(heat, dtype=np.float32)
        self.flat, self.shape = self.heat.reshape(-1), self.heat.shape
        self.high = np.array(self.shape[1:]) - 1

    def linear(self, idx: np.ndarray) -> np.ndarray:
        """Voxels (..., 4) [joint, ix, iy, iz] -> their linear indices (...)."""
        _, X, Y, Z = self.shape
        return ((idx[..., 0] * X + idx[..., 1]) * Y + idx[..., 2]) * Z + idx[..., 3]

    def voxels(self, flat: np.ndarray) -> np.ndarray:
        """Linear indices (n,) -> voxels (n, 4) [joint, ix, iy, iz]."""
        return np.stack(np.unravel_index(flat, self.shape), 1)

    def axis_maxima(self, flat: np.ndarray) -> np.ndarray:
        """The voxels of linear indices flat (n,) at least equal to their two neighbours along
        each axis inside the grid (a necessary condition of a local maximum, few operations)."""
        value = self.flat[flat]
        keep = np.ones(len(flat), bool)
        stride = 1
        for n in self.shape[:0:-1]:  # Z, Y, X
            at = (flat // stride) % n
            keep &= value >= self.flat[np.where(at > 0, flat - stride, flat)]
            keep &= value >= self.flat[np.where(at < n - 1, flat + stride, flat)]
            stride *= n
        return flat[keep]

    def around(self, idx: np.ndarray, window: int) -> np.ndarray:
        """Values (window^3, n) of the `_offsets` neighbourhood of voxels idx (n, 4), indices
        clipped to the grid (only for the voxels near a face: fixed linear offsets elsewhere).
        Neighbours first, so reductions over them run along contiguous rows."""
        _, X, Y, Z = self.shape
        lin = _linear_offsets(window, Y, Z) + self.linear(idx)[None]
        r = window // 2
        edge = np.flatnonzero(((idx[:, 1:] < r) | (idx[:, 1:] > self.high - r)).any(1))
        if len(edge):
            xyz = np.minimum(np.maximum(idx[None, edge, 1:] + _offsets(window)[:, None], 0), self.high)
            lin[:, edge] = ((idx[edge, 0] * X + xyz[..., 0]) * Y + xyz[..., 1]) * Z + xyz[..., 2]
        return self.flat[lin]


def peak_voxels(heat: np.ndarray, threshold: float, nms_kernel: int, grid: _Grid | None = None) -> np.ndarray:
    """Local maxima of heat (J, X, Y, Z) at or above threshold -> (n, 4) [joint, ix, iy, iz],
    row-major order: voxels equal to the maximum of their nms_kernel^3 neighbourhood (-inf
    beyond the faces).

    Only voxels at or above the threshold can be peaks, and on a trained network's output they
    are a few per cent of the grid: those are compared with their neighbours directly (one
    gather at indices clipped to the grid, `_Grid`); the whole grid is max-filtered only when most of it
    passes the threshold."""
    if nms_kernel % 2 != 1:
        raise ValueError(f"nms_kernel must be odd, got {nms_kernel}")
    g = grid if grid is not None else _Grid(heat)
    cand = np.flatnonzero(g.flat >= threshold) if threshold > -np.inf else None
    if cand is None or len(cand) * nms_kernel**3 > 2 * heat.size:  # dense: filter the grid
        t = torch.from_numpy(np.ascontiguousarray(heat, dtype=np.float32))
        return torch.nonzero((t == max_filter(t, nms_kernel)) & (t >= threshold)).numpy()
    if nms_kernel > 1 and len(cand):
        cand = g.axis_maxima(cand)  # cheap first cut
        cand = cand[g.around(g.voxels(cand), nms_kernel).max(0) == g.flat[cand]]
    return g.voxels(cand)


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


def refine(heat: np.ndarray, idx: np.ndarray, window: int, grid: _Grid | None = None) -> np.ndarray:
    """Heatmap-weighted mean voxel index (n, 3) float64 over the window around each peak."""
    if window % 2 != 1:
        raise ValueError(f"window must be odd, got {window}")
    if len(idx) == 0:  # no peak (e.g. views that see nobody)
        return np.zeros((0, 3))
    r = window // 2
    dims = np.array(heat.shape[1:])
    radius = np.minimum(np.minimum(idx[:, 1:], dims - 1 - idx[:, 1:]), r)  # (n, 3)
    values = (grid if grid is not None else _Grid(heat)).around(idx, window)  # (W^3, n)
    w = np.maximum(values, 0).astype(np.float64)
    edge = np.flatnonzero((radius < r).any(1))  # windows to shrink
    if len(edge):
        ok = np.abs(np.arange(-r, r + 1))[None, None] <= radius[edge, :, None]  # (e, 3, W)
        centred = ok[:, 0, :, None, None] & ok[:, 1, None, :, None] & ok[:, 2, None, None, :]
        w[:, edge] *= centred.reshape(len(edge), -1).T
    total = w.sum(0)[:, None]
    mean = idx[:, 1:] + (w.T @ _offsets(window)) / np.maximum(total, 1e-12)
    return np.where(total > 0, mean, idx[:, 1:].astype(np.float64))


def find_peaks(
    heat: torch.Tensor, grid: VoxelGrid, cfg: DecodeConfig | None = None, subvoxel: bool = True
) -> Peaks:
    """Heatmaps (J, X, Y, Z) -> per joint (world xyz (n, 3), scores (n,)), strongest first.
    `subvoxel=False` gives plain voxel centres (the paper's ablation baseline)."""
    cfg = cfg or DecodeConfig()
    h = heat.detach().float().cpu().numpy()  # any strides
    g = _Grid(h)
    idx = peak_voxels(h, cfg.peak_threshold, cfg.nms_kernel, g)
    scores = g.flat[g.linear(idx)].astype(np.float64)
    pos = refine(h, idx, cfg.window, g) if subvoxel else idx[:, 1:].astype(np.float64)
    world = grid.index_to_world(pos)
    joint = idx[:, 0]
    order = np.lexsort((-scores, joint))  # by joint, strongest first, ties in order
    j, sc = joint[order], scores[order]
    if np.any((j[1:] == j[:-1]) & (sc[1:] == sc[:-1])):  # maxima within the NMS radius are equal
        order = order[_break_plateaus(j, idx[order, 1:], cfg.nms_kernel // 2)]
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
        for axis in range(3):  # Chebyshev <= radius
            near &= np.abs(v[:, None, axis] - v[None, :, axis]) <= radius
        keep[a:b] = ~np.triu(near, 1).any(0)
    return keep
