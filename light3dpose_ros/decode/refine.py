"""Joint positions from the 2D heatmaps around each decoded person (after the 3D decoder).

`refine_joints` moves every decoded joint to the maximum of the multi-view heatmap vote near it
(decode/search.py; with the 2D PAFs ranking rival maxima by the limb from the joint's parent),
removes joints and people without multi-view support, and fills missing joints
(decode/complete.py). All joints of all people are searched together. The rules, their
parameters and their measured effect: docs/refine.md.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ..config import DecodeConfig
from ..layout import CMU14_LIMBS, NUM_JOINTS
from ..model.voxels import VoxelGrid
from ..types import Skeleton3D
from .complete import complete_from_views, complete_from_volume
from .sampling import MapProjector, ViewHeat, ViewPafs, VolumeHeat
from .search import Vote, cube_neighbours, cube_offsets, distinct_maxima, search, support

_PARENT_LIMB = np.full(NUM_JOINTS, -1)  # joint -> limb to it
for _limb, (_, _b) in enumerate(CMU14_LIMBS):
    _PARENT_LIMB[_b] = _limb
_LIMB_FIRST = np.array([a for a, _ in CMU14_LIMBS])


def _search_with_parent(
    vote: Vote,
    pafs: ViewPafs,
    types: torch.Tensor,
    joint: np.ndarray,
    start: torch.Tensor,
    bodies: np.ndarray,
    cfg: DecodeConfig,
) -> torch.Tensor:
    """`search` whose coarse stage keeps `refine_candidates` distinct maxima of the vote and
    picks among them by vote + refine_paf * the 2D PAF score of the limb from the joint's
    parent (bodies (K, 14, 3): each row's decoded person); then the fine stages from there."""
    dev = start.device
    idx = torch.arange(len(start), device=dev)
    points, step = int(cfg.refine_points), float(cfg.refine_steps[0])
    cand = start[:, None] + torch.as_tensor(cube_offsets(points, step), device=dev)[None]
    v = vote(types, cand)
    table = cube_neighbours(points, step, cfg.refine_candidate_spacing * step)
    top_k = distinct_maxima(v, table, int(cfg.refine_candidates))
    top, score = cand[idx[:, None], top_k], v[idx[:, None], top_k]
    limb = _PARENT_LIMB[joint]
    parent = bodies[np.arange(len(limb)), np.where(limb >= 0, _LIMB_FIRST[limb], 0)]
    has = (limb >= 0) & np.isfinite(parent).all(-1)
    if has.any():
        h = torch.as_tensor(np.nonzero(has)[0], device=dev)
        a_pts = torch.as_tensor(parent[has], dtype=torch.float32, device=dev)
        ls = pafs.limb(
            torch.as_tensor(limb[has], device=dev),
            a_pts[:, None].expand(-1, top_k.shape[1], 3),
            top[h],
            int(cfg.refine_paf_samples),
        )
        score = score.index_add(0, h, cfg.refine_paf * ls)
    best = top[idx, score.argmax(1)]
    return search(vote, types, best, cfg, tuple(cfg.refine_steps[1:]))


def refine_joints(
    people: Sequence[Skeleton3D],
    heat: torch.Tensor,
    project: MapProjector,
    cfg: DecodeConfig,
    volume: torch.Tensor | None = None,
    grid: VoxelGrid | None = None,
    paf: torch.Tensor | None = None,
) -> list[Skeleton3D]:
    """People with joints refined on (and completed from) the 2D heatmaps (docs/refine.md).

    heat (1, V, 14, h, w) the views' heatmaps; project the views' MapProjector (built once per
    rig by its owner, the Estimator);
    volume (>= 14, X, Y, Z) the network output on `grid` (for the prior and `complete_volume`;
    without it they are skipped); paf (1, V, 13, 2, h, w) the views' PAFs (for `refine_paf`).
    Returns new Skeleton3D objects (person scores kept; `extra` counts "refined", "completed",
    "from_volume" and "dropped" joints, and lists the "volume_joints"); a completed joint's score is `refine_min_heat`, one
    from the volume scores less.
    """
    people = list(people)
    if not people or not cfg.refine or heat.shape[1] == 0:
        return people
    dev = heat.device
    vol = VolumeHeat(volume, grid) if volume is not None and grid is not None else None
    pafs = ViewPafs(paf, project) if paf is not None else None
    views = ViewHeat(heat, project)
    vote = Vote(views, vol, cfg)
    joints = np.stack([p.joints for p in people])  # (P, 14, 3)
    scores = np.stack([p.joint_scores for p in people])
    P = len(people)
    pi, ji = np.nonzero(np.isfinite(joints).all(-1))
    keep = np.ones(P, bool)
    refined = np.zeros(P, int)
    dropped = np.zeros(P, int)
    if len(pi):
        start = torch.as_tensor(joints[pi, ji], dtype=torch.float32, device=dev)
        types = torch.as_tensor(ji, device=dev)
        if pafs is not None and cfg.refine_paf > 0:
            best = _search_with_parent(vote, pafs, types, ji, start, joints[pi], cfg)
        else:
            best = search(vote, types, start, cfg)
        ok, looked = support(views, types, best, cfg)
        near = ((best - start).norm(dim=-1) <= cfg.refine_radius).cpu().numpy()
        accept = ok & near
        drop = (looked & ~accept) if cfg.refine_drop else np.zeros_like(accept)
        if cfg.refine_max_unsupported < 1.0:  # most joints lack multi-view support
            count = np.bincount(pi, minlength=P)
            share = np.bincount(pi, weights=looked & ~ok, minlength=P) / np.maximum(count, 1)
            keep = ~((count > 0) & (share > cfg.refine_max_unsupported))
        moved = best.double().cpu().numpy()
        joints[pi[accept], ji[accept]] = moved[accept]
        joints[pi[drop], ji[drop]], scores[pi[drop], ji[drop]] = np.nan, 0.0
        refined = np.bincount(pi[accept], minlength=P)
        dropped = np.bincount(pi[drop], minlength=P)
    before = np.isfinite(joints[..., 0]).sum(-1)
    supported = before
    from_volume = np.zeros(joints.shape[:2], bool)  # (P, 14)
    if cfg.complete:
        sub = np.nonzero(keep)[0]
        j_sub, s_sub = joints[sub], scores[sub]
        complete_from_views(vote, views, j_sub, s_sub, cfg, dev, pafs)
        joints[sub] = j_sub
        supported = np.isfinite(joints[..., 0]).sum(-1)
        if cfg.complete_volume and vol is not None:
            seen = np.isfinite(j_sub[..., 0])
            complete_from_volume(vol, j_sub, s_sub, cfg, dev)
            from_volume[sub] = np.isfinite(j_sub[..., 0]) & ~seen
        joints[sub], scores[sub] = j_sub, s_sub
    completed = supported - before
    guessed = np.isfinite(joints[..., 0]).sum(-1) - supported
    out = []
    for p, person in enumerate(people):
        if not keep[p] or supported[p] < cfg.min_joints:
            continue  # unsupported, or too few joints left (decoder rule; guesses not counted)
        extra = dict(
            person.extra,
            refined=int(refined[p]),
            completed=int(completed[p]),
            from_volume=int(guessed[p]),
            dropped=int(dropped[p]),
            volume_joints=[int(j) for j in np.flatnonzero(from_volume[p])],
        )
        out.append(Skeleton3D(joints[p], scores[p], person.score, person.id, person.layout, extra))
    return out
