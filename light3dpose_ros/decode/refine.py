"""Fine joint positions from the 2D heatmaps around each decoded joint (after the 3D decoder).

The volumetric network finds and groups people on a coarse grid (15 cm voxels on the CPU default),
and its sub-voxel peaks follow the spread of its predicted 3D Gaussians. The 2D heatmaps hold
more precision than that: a map pixel is a few centimetres at the person. So every decoded joint
is moved to the best multi-view agreement of its own 2D heatmap near it: the vote
U_j(x) = mean over the views that see x of heatmap_j(P_view(x)) (the same sampling as the
unprojection), maximised coarse-to-fine on small cubes of points centred on the joint
(`refine_steps`, metres between points, each cube `refine_points` per side, re-centred on the best
point of the previous one), then a per-axis log-parabola through the best point and its
neighbours (exact for a Gaussian peak).

A joint keeps its decoded position when fewer than `refine_min_views` views show its heatmap
above `refine_min_heat` at the refined point (one view only constrains a ray, not a depth) or
when the refined point is farther than `refine_radius` from where it started. Cost: per person
and joint a few thousand bilinear samples per view, all joints of all people in one call per
stage; it does not touch the volume.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ..config import DecodeConfig
from ..layout import NUM_JOINTS
from ..model.unproject import PAD, map_grid, pad_maps
from ..skeleton import Skeleton3D


def _cube(points: int, step: float, device: torch.device) -> torch.Tensor:
    """(points^3, 3) offsets of a cube of `points` per side, `step` apart, centred at 0."""
    r = (torch.arange(points, device=device, dtype=torch.float32) - (points - 1) / 2) * step
    return torch.stack(torch.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)


def _sample(padded: torch.Tensor, hw: tuple[int, int], cams: dict[str, torch.Tensor],
            joint: torch.Tensor, slot: torch.Tensor, slots: int, points: torch.Tensor
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """Heatmap of joint[k] at points[k] (K, M, 3) in every view -> values (V, K, M), 0 where
    unseen, and the seen mask (V, K, M). One bicubic grid_sample for all joints and views:
    padded (V * 14, 1, h', w') holds each view's heatmaps as separate images and row k goes to
    slot[k] of its joint's image (`slots` rows per joint)."""
    K, M, _ = points.shape
    V = padded.shape[0] // NUM_JOINTS
    grid, seen = map_grid(points.reshape(1, 1, -1, 3), cams["K"], cams["dist"], cams["R"],
                          cams["t"], cams["map_to_image"], cams["image_size"], hw)
    grid = grid.reshape(V, K, M, 2)
    batch = torch.full((V, NUM_JOINTS, slots, M, 2), -1e4, dtype=grid.dtype, device=grid.device)
    batch[:, joint, slot] = grid
    out = F.grid_sample(padded, batch.reshape(V * NUM_JOINTS, 1, slots * M, 2), mode="bicubic",
                        padding_mode="zeros", align_corners=False)
    out = out.reshape(V, NUM_JOINTS, slots, M)[:, joint, slot]         # (V, K, M)
    seen = seen.reshape(V, K, M)
    return out * seen, seen


def _vote(values: torch.Tensor, seen: torch.Tensor) -> torch.Tensor:
    """Mean over the seeing views (V, K, M) -> (K, M)."""
    return values.sum(0) / seen.sum(0).clamp_min(1)


def _parabola(lo: torch.Tensor, mid: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Sub-step offset in [-0.5, 0.5] of a log-parabola through three samples."""
    eps = 1e-6
    a, b, c = (torch.log(x.clamp_min(eps)) for x in (lo, mid, hi))
    den = a - 2 * b + c
    off = torch.where(den < -1e-9, 0.5 * (a - c) / den, torch.zeros_like(den))
    return off.clamp(-0.5, 0.5)


def refine_joints(people: Sequence[Skeleton3D], heat: torch.Tensor,
                  cams: dict[str, torch.Tensor], cfg: DecodeConfig) -> list[Skeleton3D]:
    """People with joints moved to their 2D heatmaps' multi-view peak (see the module doc).

    heat (1, V, 14, h, w) the views' heatmaps; cams the camera tensors of `unproject_views`.
    Returns new Skeleton3D objects (same scores, `extra["refined"]` = joints moved).
    """
    people = list(people)
    if not people or not cfg.refine or heat.shape[1] == 0:
        return people
    dev = heat.device
    joints = np.stack([p.joints for p in people])                      # (P, 14, 3)
    pi, ji = np.nonzero(np.isfinite(joints).all(-1))
    if len(pi) == 0:
        return people
    V, (h, w) = heat.shape[1], heat.shape[-2:]
    padded = pad_maps(heat[0].float()).reshape(V * NUM_JOINTS, 1, h + 2 * PAD, w + 2 * PAD)
    cams = {k: x.float() for k, x in cams.items()}
    start = torch.as_tensor(joints[pi, ji], dtype=torch.float32, device=dev)   # (K, 3)
    jt = torch.as_tensor(ji, device=dev)
    slot_np = np.zeros(len(ji), dtype=np.int64)                        # rank among its joint type
    for j in np.unique(ji):
        slot_np[ji == j] = np.arange(int((ji == j).sum()))
    slot = torch.as_tensor(slot_np, device=dev)
    slots = int(slot_np.max()) + 1

    def sample(points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return _sample(padded, (h, w), cams, jt, slot, slots, points)

    rows = torch.arange(len(start), device=dev)
    best, score, step = start, torch.zeros(len(start), device=dev), 0.0
    for step in cfg.refine_steps:
        cand = best[:, None] + _cube(int(cfg.refine_points), float(step), dev)[None]  # (K, M, 3)
        s = _vote(*sample(cand))
        k = s.argmax(1)
        best, score = cand[rows, k], s[rows, k]
    if step > 0:                                                       # log-parabola per axis
        eye = torch.eye(3, device=dev) * float(step)
        around = torch.cat([best[:, None] - eye[None], best[:, None] + eye[None]], 1)  # (K, 6, 3)
        s = _vote(*sample(around))
        offset = torch.stack([_parabola(s[:, a], score, s[:, 3 + a]) for a in range(3)], -1)
        best = best + offset * float(step)
    # acceptance: enough views see a heatmap peak there, and it stayed near the decoded joint
    per_view, _ = sample(best[:, None])                                # (V, K, 1)
    views_ok = (per_view[..., 0] >= cfg.refine_min_heat).sum(0) >= cfg.refine_min_views
    near = (best - start).norm(dim=-1) <= cfg.refine_radius
    accept = (views_ok & near).cpu().numpy()
    moved = best.double().cpu().numpy()
    out = []
    for p_idx, p in enumerate(people):
        j_new = p.joints.copy()
        sel = (pi == p_idx) & accept
        j_new[ji[sel]] = moved[sel]
        extra = dict(p.extra)
        extra["refined"] = int(sel.sum())
        out.append(Skeleton3D(j_new, p.joint_scores.copy(), p.score, p.id, p.layout, extra))
    return out
