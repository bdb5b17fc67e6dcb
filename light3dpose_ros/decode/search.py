"""The searched score of refinement and completion, and the search for its maximum.

`Vote`: the mean over the views that see a point of their bicubic heatmap of the joint, plus the
network's 3D heatmap as a prior weighted by 1 / max(views, `refine_prior_views`). `search`: its
maximum, coarse to fine on cubes, then a per-axis log-parabola; `distinct_maxima`: the best
points that are no neighbours of a better one; `support`: which points enough views show
(docs/refine.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np
import torch
from scipy.spatial import cKDTree

from ..config import DecodeConfig
from .sampling import ViewHeat, VolumeHeat

_LOG_FLOOR = 1e-6  # log-parabola: samples are clamped to this before the log
_CURVED = -1e-9  # ... and give an offset only where the log-curvature is below this (a peak)


class Vote:
    """The searched score of rows of one joint type each: U_j(x) + w / max(n(x), floor) H_j(x)."""

    def __init__(self, views: ViewHeat, prior: VolumeHeat | None, cfg: DecodeConfig) -> None:
        self.views = views
        self.prior = prior if cfg.refine_prior > 0 else None
        self.weight = float(cfg.refine_prior)
        self.floor = int(cfg.refine_prior_views)

    def __call__(self, types: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """Points (K, M, 3), row k of joint type types[k] -> score (K, M)."""
        values, seen = self.views.per_view(types, points)
        n = seen.sum(0, dtype=torch.float32)
        mean = values.sum(0).div_(n.clamp_min(1))
        if self.prior is None:
            return mean
        prior = self.prior.at(types, points).clamp_min_(0)
        return mean.add_((self.weight / n.clamp_min_(self.floor)).mul_(prior))


@lru_cache(maxsize=16)
def cube_offsets(points: int, step: float) -> np.ndarray:
    """(points^3, 3) offsets of a cube of `points` per side, `step` apart, centred at 0."""
    r = (np.arange(points, dtype=np.float32) - np.float32((points - 1) / 2)) * np.float32(step)
    return np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)


def neighbours(offsets: np.ndarray, spacing: float, width: int) -> np.ndarray:
    """(width, Q) indices of the points closer than `spacing` to each point (itself included),
    padded with `width` (a column that is never a candidate); rows past len(offsets) empty."""
    n = len(offsets)
    pairs = cKDTree(offsets.astype(np.float64)).query_pairs(spacing, output_type="ndarray")
    d = np.linalg.norm(offsets[pairs[:, 0]].astype(np.float64) - offsets[pairs[:, 1]], axis=-1)
    pairs = pairs[d < spacing].reshape(-1, 2)
    i = np.concatenate([np.arange(n), pairs[:, 0], pairs[:, 1]])
    j = np.concatenate([np.arange(n), pairs[:, 1], pairs[:, 0]])
    order = np.lexsort((j, i))
    i, j = i[order], j[order]
    counts = np.bincount(i, minlength=n)
    out = np.full((width, int(counts.max())), width, dtype=np.int64)
    out[i, np.arange(len(i)) - np.repeat(np.cumsum(counts) - counts, counts)] = j
    return out


@lru_cache(maxsize=16)
def cube_neighbours(points: int, step: float, spacing: float) -> np.ndarray:
    off = cube_offsets(points, step)
    return neighbours(off, spacing, len(off))


def distinct_maxima(
    score: torch.Tensor, table: np.ndarray, count: int, which: np.ndarray | None = None
) -> torch.Tensor:
    """Indices (K, count) of the best points per row (K, M) that are no neighbours of a better
    pick, in order (greedy non-maximum suppression), so that one strong peak does not fill
    every slot. table (M', Q) (or (T, M', Q) with `which` (K,) picking each row's), M' >= M:
    each point's neighbours (itself included), padded with an index >= M. -inf scores are never
    picked; a row with fewer picks repeats index 0 (as argmax over nothing left does). In numpy:
    a few small operations per pick for all rows."""
    K, M = score.shape
    s = np.concatenate([score.cpu().numpy(), np.full((K, 1), -np.inf, np.float32)], 1)
    rows = np.arange(K)[:, None]
    out = np.empty((K, min(count, M)), dtype=np.int64)
    for i in range(out.shape[1]):
        k = s[:, :M].argmax(1)  # first maximum
        out[:, i] = k
        near = table[k] if which is None else table[which, k]  # (K, Q)
        s[rows, np.minimum(near, M)] = -np.inf
    return torch.as_tensor(out, device=score.device)


def _parabola(lo: torch.Tensor, mid: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Sub-step offset in [-0.5, 0.5] of a log-parabola through three samples."""
    a, b, c = (torch.log(x.clamp_min(_LOG_FLOOR)) for x in (lo, mid, hi))
    den = a - 2 * b + c
    off = torch.where(den < _CURVED, 0.5 * (a - c) / den, torch.zeros_like(den))
    return off.clamp(-0.5, 0.5)


def search(
    vote: Vote,
    types: torch.Tensor,
    start: torch.Tensor,
    cfg: DecodeConfig,
    steps: Sequence[float] | None = None,
) -> torch.Tensor:
    """Coarse-to-fine maximum of each row's vote from start[k] (K, 3) -> (K, 3). The
    log-parabola through the best point and its two neighbours per axis takes them from the
    last cube where the best point is inside it (only rows on its faces are sampled again)."""
    dev = start.device
    idx = torch.arange(len(start), device=dev)
    best, score, step = start, torch.zeros(len(start), device=dev), 0.0
    P = int(cfg.refine_points)
    s = k = None
    for step in cfg.refine_steps if steps is None else steps:
        cand = best[:, None] + torch.as_tensor(cube_offsets(P, float(step)), device=dev)[None]
        s = vote(types, cand)
        k = s.argmax(1)
        best, score = cand[idx, k], s[idx, k]
    if step > 0 and s is not None and k is not None:  # log-parabola per axis
        stride = torch.tensor([P * P, P, 1], device=dev)
        at = torch.stack([k // (P * P), (k // P) % P, k % P], 1)  # (K, 3) cube position
        inner = ((at > 0) & (at < P - 1)).all(1)
        lo = s.gather(1, (k[:, None] - stride).clamp_min(0))  # (K, 3) best - step
        hi = s.gather(1, (k[:, None] + stride).clamp_max(s.shape[1] - 1))  # best + step
        if not bool(inner.all()):
            out = torch.nonzero(~inner)[:, 0]
            eye = torch.eye(3, device=dev) * float(step)
            around = torch.cat([best[out, None] - eye[None], best[out, None] + eye[None]], 1)
            sa = vote(types[out], around)  # (K', 6)
            lo[out], hi[out] = sa[:, :3], sa[:, 3:]
        best = best + _parabola(lo, score[:, None], hi) * float(step)
    return best


def support(
    views: ViewHeat, types: torch.Tensor, points: torch.Tensor, cfg: DecodeConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Per point (K, 3), as bool arrays: supported (>= refine_min_views views show the joint)
    and looked at (>= refine_drop_views views see the point: enough views that a missing second
    one is evidence against the joint, not an occlusion)."""
    values, seen = views.per_view(types, points[:, None])
    shows = values[..., 0] >= cfg.refine_min_heat
    looked = seen[..., 0].sum(0) >= max(cfg.refine_min_views, cfg.refine_drop_views)
    return (shows.sum(0) >= cfg.refine_min_views).cpu().numpy(), looked.cpu().numpy()
