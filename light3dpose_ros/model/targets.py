"""3D ground truth (OpenPose's construction in 3D) and the volumetric losses.

Heatmaps: per joint a Gaussian exp(-d^2 / (2 sigma^2)) around each person's joint, max over
people. PAFs: per limb the unit vector from its first to its second joint at every voxel within
`paf_radius` of the segment (a cylinder: the projection onto the segment's line falls between the
two joints), averaged over the people whose limbs cover the voxel. Missing (NaN) joints make no
Gaussian and no limb; padded people are all-NaN. Lengths (sigma, radius) are metres.

Loss: SmoothL1 (default; L1, L2) per channel group, with the heatmap / vectormap weight ratio of
the paper's ablation. The probe in docs/notes found SmoothL1 with a small beta collapsing sparse
3D heatmaps to zero; the defaults here counter it two ways: beta = 1 (for targets in [0, 1] this is
0.5 x MSE near the data) and a foreground weight: each voxel's error counts 1 + fg_weight x
(target heatmap value) for heatmaps and 1 + fg_weight x (limb covered) for PAFs.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ..layout import CMU14_LIMBS
from .voxels import VoxelGrid

LIMB_INDEX = torch.tensor(CMU14_LIMBS, dtype=torch.long)  # (13, 2)
MAX_CHUNK = 2**24  # elements of one (B, people, J or L, N) tensor; people chunked above it


def _points(points: torch.Tensor | VoxelGrid, joints: torch.Tensor) -> tuple[tuple[int, ...], torch.Tensor]:
    """Grid shape and voxel centres as (B, N, 3): one grid for all samples ((Qx, Qy, Qz, 3) or a
    VoxelGrid) or one per sample ((B, Qx, Qy, Qz, 3), e.g. randomly placed cubes)."""
    if isinstance(points, VoxelGrid):
        points = points.centers(device=joints.device, dtype=joints.dtype)
    pts = points.to(device=joints.device, dtype=joints.dtype)
    if pts.ndim == 4:
        pts = pts[None]
    if pts.ndim != 5 or pts.shape[-1] != 3 or pts.shape[0] not in (1, joints.shape[0]):
        raise ValueError(
            f"targets: points must be (Qx, Qy, Qz, 3) or (B, Qx, Qy, Qz, 3) with "
            f"B = {joints.shape[0]}, got {tuple(points.shape)}"
        )
    return tuple(pts.shape[1:-1]), pts.reshape(pts.shape[0], -1, 3).expand(joints.shape[0], -1, 3)


def _chunks(P: int, per_person: int) -> list[slice]:
    step = max(1, MAX_CHUNK // max(1, per_person))
    return [slice(i, min(P, i + step)) for i in range(0, P, step)]


def _sq_dist(flat: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """|flat_n - q|^2 as (B, p, J, N) for points flat (B, N, 3), q (B, p, J, 3), by a matmul."""
    cross = torch.einsum("bnk,bpjk->bpjn", flat, q)
    sq = (flat * flat).sum(-1)[:, None, None]  # (B, 1, 1, N)
    return (sq - 2.0 * cross + (q * q).sum(-1, keepdim=True)).clamp_min(0.0)


def make_heatmaps(joints: torch.Tensor, points: torch.Tensor | VoxelGrid, sigma: float) -> torch.Tensor:
    """joints (B, P, J, 3) world (NaN = missing) -> (B, J, *grid) Gaussians, max over people."""
    B, P, J, _ = joints.shape
    grid_shape, flat = _points(points, joints)  # (B, N, 3)
    N = flat.shape[1]
    heat = torch.zeros(B, J, N, dtype=joints.dtype, device=joints.device)
    for sl in _chunks(P, B * J * N):
        jt = joints[:, sl]  # (B, p, J, 3)
        ok = torch.isfinite(jt).all(-1, keepdim=True)  # (B, p, J, 1)
        g = torch.exp(-_sq_dist(flat, torch.nan_to_num(jt)) / (2.0 * sigma**2))
        heat = torch.maximum(heat, (g * ok).amax(1))  # (B, J, N)
    return heat.reshape(B, J, *grid_shape)


def make_pafs(
    joints: torch.Tensor, points: torch.Tensor | VoxelGrid, radius: float, limbs: torch.Tensor = LIMB_INDEX
) -> torch.Tensor:
    """joints (B, P, J, 3) -> (B, 3 L, *grid): unit limb vectors near each limb, mean over people."""
    B, P, _, _ = joints.shape
    L = limbs.shape[0]
    grid_shape, flat = _points(points, joints)  # (B, N, 3)
    N = flat.shape[1]
    total = torch.zeros(B, L, 3, N, dtype=joints.dtype, device=joints.device)
    count = torch.zeros(B, L, 1, N, dtype=joints.dtype, device=joints.device)
    for sl in _chunks(P, B * L * N):
        jt = joints[:, sl]
        a, b = jt[:, :, limbs[:, 0]], jt[:, :, limbs[:, 1]]  # (B, p, L, 3)
        seg = b - a
        length = seg.norm(dim=-1, keepdim=True)  # (B, p, L, 1)
        valid = torch.isfinite(length) & (length > 1e-6)
        unit = torch.where(valid, seg / length.clamp_min(1e-6), torch.zeros_like(seg))
        a0 = torch.where(valid, a, torch.zeros_like(a))
        along = torch.einsum("bnk,bplk->bpln", flat, unit) - (a0 * unit).sum(-1, keepdim=True)
        perp2 = _sq_dist(flat, a0) - along**2  # (B, p, L, N)
        length = torch.where(valid, length, torch.zeros_like(length))
        w = ((along >= -radius) & (along <= length + radius) & (perp2 <= radius**2) & valid).to(joints.dtype)
        total += torch.einsum("bpln,bplk->blkn", w, unit)
        count += w.sum(1).unsqueeze(2)
    paf = total / count.clamp_min(1.0)
    return paf.reshape(B, 3 * L, *grid_shape)


def make_targets(
    joints: torch.Tensor, points: torch.Tensor | VoxelGrid, sigma: float, paf_radius: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Ground truth for a batch: (heat (B, 14, *grid), paf (B, 39, *grid)), limb-major PAFs.
    points: (Qx, Qy, Qz, 3), a VoxelGrid, or (B, Qx, Qy, Qz, 3) per-sample voxel centres."""
    if joints.ndim != 4 or joints.shape[-1] != 3:
        raise ValueError(f"make_targets: joints must be (B, P, J, 3), got {tuple(joints.shape)}")
    return make_heatmaps(joints, points, sigma), make_pafs(joints, points, paf_radius)


def _elementwise(pred: torch.Tensor, target: torch.Tensor, kind: str, beta: float) -> torch.Tensor:
    if kind == "smoothl1":
        return F.smooth_l1_loss(pred, target, reduction="none", beta=beta)
    if kind == "l1":
        return (pred - target).abs()
    if kind == "l2":
        return (pred - target) ** 2
    raise ValueError(f"unknown loss kind {kind!r}; expected 'smoothl1', 'l1' or 'l2'")


def volumetric_loss_terms(
    pred: torch.Tensor,
    target: torch.Tensor | tuple[torch.Tensor, ...],
    kind: str = "smoothl1",
    beta: float = 1.0,
    fg_weight: float = 10.0,
    n_joints: int = 14,
) -> dict[str, torch.Tensor]:
    """Heatmap and vectormap losses (weighted means over voxels and channels) as a dict."""
    if isinstance(target, (tuple, list)):
        target = torch.cat(list(target), dim=1)
    if pred.shape != target.shape:
        raise ValueError(f"volumetric_loss: pred {tuple(pred.shape)} != target {tuple(target.shape)}")
    pred = pred.float()
    ph, pp = pred[:, :n_joints], pred[:, n_joints:]
    th, tp = target[:, :n_joints].float(), target[:, n_joints:].float()
    wh = 1.0 + fg_weight * th.clamp(0, 1)
    B, L3 = tp.shape[:2]
    covered = tp.reshape(B, L3 // 3, 3, *tp.shape[2:]).abs().sum(2, keepdim=True) > 0
    wp = (1.0 + fg_weight * covered.to(tp.dtype)).expand(-1, -1, 3, *([-1] * (tp.ndim - 2)))
    wp = wp.reshape(tp.shape)
    heat = (wh * _elementwise(ph, th, kind, beta)).sum() / wh.sum()
    paf = (wp * _elementwise(pp, tp, kind, beta)).sum() / wp.sum()
    return {"heat": heat, "paf": paf}


def volumetric_loss(
    pred: torch.Tensor,
    target: torch.Tensor | tuple[torch.Tensor, ...],
    kind: str = "smoothl1",
    heat_weight_ratio: float = 1.0,
    beta: float = 1.0,
    fg_weight: float = 10.0,
    n_joints: int = 14,
) -> torch.Tensor:
    """heat_weight_ratio * L_heat + L_paf. target: (B, 14 + 39, ...) or (heat, paf) from
    make_targets. fg_weight = 0 gives plain unweighted means."""
    terms = volumetric_loss_terms(pred, target, kind, beta, fg_weight, n_joints)
    return heat_weight_ratio * terms["heat"] + terms["paf"]
