"""Joint positions from the 2D heatmaps around each decoded person (after the 3D decoder).

The volumetric network finds and groups people on a coarse grid (15 cm voxels on the CPU default),
and its sub-voxel peaks follow the spread of its predicted 3D Gaussians. The 2D heatmaps hold
more precision than that. Every joint is scored by its vote
U_j(x) = mean over the views that see x of heatmap_j(P_view(x)), sampled bicubically (bilinear
sampling puts every maximum on a map pixel centre, several centimetres at the person).

- Prior (`refine_prior` w): the searched score is U_j(x) + w / max(n(x), 3) * H_j(x), with H_j
  the network's own 3D heatmap (trilinear) and n(x) the views that see x. The network has seen
  the whole body, so H_j tells which of two 2D maxima belongs to this person; its weight falls
  as views are added, as the vote grows more certain (the mean over n views), so a sharp
  multi-view vote is not pulled towards the coarser volume.
- Refinement: each decoded joint moves to the maximum of that score near it, searched
  coarse-to-fine on cubes of `refine_points`^3 points (`refine_steps` metres apart, each cube
  centred on the best point of the previous one), then a per-axis log-parabola (exact for a
  Gaussian peak).
- PAFs (`refine_paf`): on the coarse cube, a few distinct maxima of the score compete by
  score + refine_paf * the 2D PAF line integral of the limb from the joint's parent (mean over
  the views seeing both ends of the mean PAF . limb direction, OpenPose's limb score): of two
  nearby wrists the one whose forearm field reaches this person's elbow wins. Completion ranks
  its shell points the same way against the anchor joint.
- Completion (`complete`): a joint the decoder left out is searched on a shell around a found
  neighbour in the limb tree (0.5-1.5 x that limb's nominal length), then refined the same way;
  it is added only where it passes the support test below and no other person already has that
  joint within `complete_exclusion`.
- Completion from the volume (`complete_volume`): a joint still missing after that (seen in
  fewer than two views: occluded, out of frame) is put at the maximum of the network's own 3D
  heatmap of that joint on the same shell, if that maximum is >= `complete_volume_min_heat`.
  The network was trained on every GT joint, seen or not, so its heatmap holds a learned guess
  of hidden joints. Such a joint's score is its heatmap value, capped below
  `refine_min_heat`: joints with score >= `refine_min_heat` have 2D support, lower ones are
  guesses.
- Support: a refined or completed point counts when at least `refine_min_views` views show the
  joint's heatmap >= `refine_min_heat` there (one view only constrains a ray, not a depth). A
  decoded joint without support at its refined point, or one that moved more than
  `refine_radius`, is removed (`refine_drop`) where >= `refine_drop_views` views look at it, so
  that completion searches it again near its neighbour; where fewer views look (a one-camera
  rig, the edge of the rig's field) it keeps its decoded position. A person more than
  `refine_max_unsupported` of whose joints lack support where >= `refine_drop_views` views look
  is removed, and so is one left with fewer than `min_joints` joints.

All joints of all people are searched together (one projection and one grid_sample per stage,
decode/sampling.py); completion computes, per phase (outwards, inwards), every row whose anchor
is found in one batch and accepts them level by level, so the results equal the level-by-level
search. The volume is only sampled at the search points, so the cost grows with people x joints
x views, not with the grid. The numbers of the search (candidates, spacings, shells) are
DecodeConfig fields.
"""
from __future__ import annotations

from functools import lru_cache
from typing import Callable, Sequence

import numpy as np
import torch
from scipy.spatial import cKDTree

from ..config import DecodeConfig
from ..layout import CMU14_LIMBS, NOMINAL_LIMB_LENGTH, NUM_JOINTS
from ..model.voxels import VoxelGrid
from ..types import Skeleton3D
from .sampling import MapProjector, ViewHeat, ViewPafs, VolumeHeat

_LOG_FLOOR = 1e-6    # log-parabola: samples are clamped to this before the log
_CURVED = -1e-9      # ... and give an offset only where the log-curvature is below this (a peak)

Row = tuple[int, int, int, int]
"""A completion row: (person, anchor joint, target joint, limb)."""


class _Vote:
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
def _cube_offsets(points: int, step: float) -> np.ndarray:
    """(points^3, 3) offsets of a cube of `points` per side, `step` apart, centred at 0."""
    r = (np.arange(points, dtype=np.float32) - np.float32((points - 1) / 2)) * np.float32(step)
    return np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)


@lru_cache(maxsize=64)
def _shell_offsets(length: float, radii: tuple[float, float], step: float, directions: int
                   ) -> np.ndarray:
    """(M, 3) offsets on spheres of radii[0]-radii[1] x length, `step` apart (Fibonacci
    directions)."""
    i = np.arange(directions) + 0.5
    z = 1 - 2 * i / directions
    phi = np.pi * (1 + 5 ** 0.5) * i
    d = np.stack([np.sqrt(1 - z ** 2) * np.cos(phi), np.sqrt(1 - z ** 2) * np.sin(phi), z], -1)
    r = np.arange(radii[0] * length, radii[1] * length + 1e-9, step)
    return (r[:, None, None] * d[None]).reshape(-1, 3).astype(np.float32)


def _neighbours(offsets: np.ndarray, spacing: float, width: int) -> np.ndarray:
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


@lru_cache(maxsize=8)
def _shell_tables(radii: tuple[float, float], step: float, directions: int, spacing: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every limb's shell offsets (13, M, 3), padded by repeating their points, their sizes
    (13,) and their neighbour tables (13, M, Q) for `spacing`."""
    shells = [_shell_offsets(length, radii, step, directions) for length in NOMINAL_LIMB_LENGTH]
    size = np.array([len(s) for s in shells])
    M = int(size.max())
    tabs = [_neighbours(s, spacing, M) for s in shells]
    table = np.full((len(tabs), M, max(t.shape[1] for t in tabs)), M, dtype=np.int64)
    for k, t in enumerate(tabs):
        table[k, :, :t.shape[1]] = t
    return np.stack([s[np.arange(M) % len(s)] for s in shells]), size, table


class _Shells:
    """The shells of `_shell_tables` for a config, as tensors on a device."""

    def __init__(self, cfg: DecodeConfig, device: torch.device) -> None:
        offsets, self.size, table = _shell_tables(
            (float(cfg.complete_shell[0]), float(cfg.complete_shell[1])),
            float(cfg.complete_shell_step), int(cfg.complete_shell_directions),
            float(cfg.complete_candidate_spacing))
        self.offsets = torch.as_tensor(offsets, device=device)            # (13, M, 3)
        self.table = table                                                 # (13, M, Q) numpy
        self.device = device


@lru_cache(maxsize=16)
def _cube_neighbours(points: int, step: float, spacing: float) -> np.ndarray:
    off = _cube_offsets(points, step)
    return _neighbours(off, spacing, len(off))


def _distinct_maxima(score: torch.Tensor, table: np.ndarray, count: int,
                     which: np.ndarray | None = None) -> torch.Tensor:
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
        k = s[:, :M].argmax(1)                                         # first maximum
        out[:, i] = k
        near = table[k] if which is None else table[which, k]          # (K, Q)
        s[rows, np.minimum(near, M)] = -np.inf
    return torch.as_tensor(out, device=score.device)


def _parabola(lo: torch.Tensor, mid: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Sub-step offset in [-0.5, 0.5] of a log-parabola through three samples."""
    a, b, c = (torch.log(x.clamp_min(_LOG_FLOOR)) for x in (lo, mid, hi))
    den = a - 2 * b + c
    off = torch.where(den < _CURVED, 0.5 * (a - c) / den, torch.zeros_like(den))
    return off.clamp(-0.5, 0.5)


def _search(vote: _Vote, types: torch.Tensor, start: torch.Tensor, cfg: DecodeConfig,
            steps: Sequence[float] | None = None) -> torch.Tensor:
    """Coarse-to-fine maximum of each row's vote from start[k] (K, 3) -> (K, 3). The
    log-parabola through the best point and its two neighbours per axis takes them from the
    last cube where the best point is inside it (only rows on its faces are sampled again)."""
    dev = start.device
    idx = torch.arange(len(start), device=dev)
    best, score, step = start, torch.zeros(len(start), device=dev), 0.0
    P = int(cfg.refine_points)
    s = k = None
    for step in (cfg.refine_steps if steps is None else steps):
        cand = best[:, None] + torch.as_tensor(_cube_offsets(P, float(step)), device=dev)[None]
        s = vote(types, cand)
        k = s.argmax(1)
        best, score = cand[idx, k], s[idx, k]
    if step > 0 and s is not None and k is not None:                  # log-parabola per axis
        stride = torch.tensor([P * P, P, 1], device=dev)
        at = torch.stack([k // (P * P), (k // P) % P, k % P], 1)       # (K, 3) cube position
        inner = ((at > 0) & (at < P - 1)).all(1)
        lo = s.gather(1, (k[:, None] - stride).clamp_min(0))            # (K, 3) best - step
        hi = s.gather(1, (k[:, None] + stride).clamp_max(s.shape[1] - 1))  # best + step
        if not bool(inner.all()):
            out = torch.nonzero(~inner)[:, 0]
            eye = torch.eye(3, device=dev) * float(step)
            around = torch.cat([best[out, None] - eye[None], best[out, None] + eye[None]], 1)
            sa = vote(types[out], around)                              # (K', 6)
            lo[out], hi[out] = sa[:, :3], sa[:, 3:]
        best = best + _parabola(lo, score[:, None], hi) * float(step)
    return best


def _support(views: ViewHeat, types: torch.Tensor, points: torch.Tensor, cfg: DecodeConfig
             ) -> tuple[np.ndarray, np.ndarray]:
    """Per point (K, 3), as bool arrays: supported (>= refine_min_views views show the joint)
    and looked at (>= refine_drop_views views see the point: enough views that a missing second
    one is evidence against the joint, not an occlusion)."""
    values, seen = views.per_view(types, points[:, None])
    shows = values[..., 0] >= cfg.refine_min_heat
    looked = seen[..., 0].sum(0) >= max(cfg.refine_min_views, cfg.refine_drop_views)
    return (shows.sum(0) >= cfg.refine_min_views).cpu().numpy(), looked.cpu().numpy()


def _tree_levels() -> list[list[int]]:
    """CMU14_LIMBS grouped by depth from the neck (no two limbs of a level share a joint)."""
    depth = {0: 0}
    levels: list[list[int]] = []
    for limb, (a, b) in enumerate(CMU14_LIMBS):                       # tree order: parent first
        depth[b] = depth[a] + 1
        while len(levels) < depth[b]:
            levels.append([])
        levels[depth[b] - 1].append(limb)
    return levels


_LEVELS = _tree_levels()
_PHASES = (([lv for lv in _LEVELS], False), ([lv for lv in reversed(_LEVELS)], True))
_PARENT_LIMB = np.full(NUM_JOINTS, -1)                     # joint -> limb to it
for _limb, (_, _b) in enumerate(CMU14_LIMBS):
    _PARENT_LIMB[_b] = _limb
_LIMB_FIRST = np.array([a for a, _ in CMU14_LIMBS])


def _search_with_parent(vote: _Vote, pafs: ViewPafs, types: torch.Tensor, joint: np.ndarray,
                        start: torch.Tensor, bodies: np.ndarray, cfg: DecodeConfig
                        ) -> torch.Tensor:
    """`_search` whose coarse stage keeps `refine_candidates` distinct maxima of the vote and
    picks among them by vote + refine_paf * the 2D PAF score of the limb from the joint's
    parent (bodies (K, 14, 3): each row's decoded person); then the fine stages from there."""
    dev = start.device
    idx = torch.arange(len(start), device=dev)
    points, step = int(cfg.refine_points), float(cfg.refine_steps[0])
    cand = start[:, None] + torch.as_tensor(_cube_offsets(points, step), device=dev)[None]
    v = vote(types, cand)
    table = _cube_neighbours(points, step, cfg.refine_candidate_spacing * step)
    top_k = _distinct_maxima(v, table, int(cfg.refine_candidates))
    top, score = cand[idx[:, None], top_k], v[idx[:, None], top_k]
    limb = _PARENT_LIMB[joint]
    parent = bodies[np.arange(len(limb)), np.where(limb >= 0, _LIMB_FIRST[limb], 0)]
    has = (limb >= 0) & np.isfinite(parent).all(-1)
    if has.any():
        h = torch.as_tensor(np.nonzero(has)[0], device=dev)
        a_pts = torch.as_tensor(parent[has], dtype=torch.float32, device=dev)
        ls = pafs.limb(torch.as_tensor(limb[has], device=dev), a_pts[:, None].expand(-1, top_k.shape[1], 3),
                       top[h], int(cfg.refine_paf_samples))
        score = score.index_add(0, h, cfg.refine_paf * ls)
    best = top[idx, score.argmax(1)]
    return _search(vote, types, best, cfg, tuple(cfg.refine_steps[1:]))


def _missing_rows(joints: np.ndarray, level: list[int], inwards: bool) -> list[Row]:
    """(person, anchor, target, limb) for every limb of `level` whose anchor joint is found and
    whose target is missing (anchor = the limb's first joint outwards, its second inwards)."""
    rows: list[Row] = []
    for limb in level:
        a, b = CMU14_LIMBS[limb]
        anchor, target = (b, a) if inwards else (a, b)
        have = np.isfinite(joints[:, anchor, 0]) & ~np.isfinite(joints[:, target, 0])
        rows += [(int(p), anchor, target, limb) for p in np.nonzero(have)[0]]
    return rows


def _by_levels(joints: np.ndarray, compute: Callable[[list[Row]], list],
               accept: Callable[[list[Row], list], None]) -> None:
    """The completion order: outwards from the neck level by level, then inwards (a wrist finds
    its elbow). A row's result depends only on its anchor, which nothing later changes (rows
    only fill missing joints), so whenever a level has rows not computed yet, every row still
    to come whose anchor is found now (later levels of this phase, and while going outwards the
    whole inward phase) is computed in one batch (`compute(rows)` -> one result per row); the
    rows are accepted level by level in the order of a level-by-level search (`accept(rows,
    results)` writes `joints`), so the results are the same."""
    done: dict[Row, object] = {}
    for phase, (levels, inwards) in enumerate(_PHASES):
        for i, level in enumerate(levels):
            rows = _missing_rows(joints, level, inwards)
            if not rows:
                continue
            if any(r not in done for r in rows):
                later = [(lv, inwards) for lv in levels[i:]] + [
                    (lv, True) for lv in _PHASES[1][0] if phase == 0]
                todo = [r for lv, inw in later for r in _missing_rows(joints, lv, inw)
                        if r not in done]
                done.update(zip(todo, compute(todo)))
            accept(rows, [done[r] for r in rows])


def _shell_candidates(shells: _Shells, rows: list[Row], joints: np.ndarray
                      ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Anchor points (K, 3), the shell points around them (K, M, 3) of each row's limb (shorter
    shells padded by repeating their points), the rows' limbs (K,) and the padding mask (K, M)."""
    r = np.asarray(rows)
    limbs = torch.as_tensor(r[:, 3], device=shells.device)
    M = int(shells.size[r[:, 3]].max())
    start = torch.as_tensor(joints[r[:, 0], r[:, 1]], dtype=torch.float32, device=shells.device)
    size = torch.as_tensor(shells.size[r[:, 3]], device=shells.device)
    pad = torch.arange(M, device=shells.device)[None] >= size[:, None]
    return start, start[:, None] + shells.offsets[limbs, :M], limbs, pad


def _ragged_vote(vote: _Vote, types: torch.Tensor, points: torch.Tensor, valid: torch.Tensor
                 ) -> torch.Tensor:
    """The vote of rows (K, M, 3) at their valid points only (K, M) (shells of different
    sizes), -inf elsewhere: each valid point is scored as a row of its own."""
    rows, cols = torch.nonzero(valid, as_tuple=True)
    out = torch.full(valid.shape, float("-inf"), device=points.device)
    out[rows, cols] = vote(types[rows], points[rows, cols][:, None])[:, 0]
    return out


def _complete(vote: _Vote, views: ViewHeat, joints: np.ndarray, scores: np.ndarray,
              cfg: DecodeConfig, device: torch.device, pafs: ViewPafs | None = None) -> None:
    """Fill missing joints (in place) from found limb-tree neighbours, in `_by_levels` order.
    With `pafs`, the `complete_candidates` best shell points by vote are re-ranked by vote +
    refine_paf * the limb's 2D PAF score to the neighbour (which of two wrists belongs to this
    elbow)."""
    shells = _Shells(cfg, device)

    def compute(rows: list[Row]) -> list:
        start, cand, limbs, pad = _shell_candidates(shells, rows, joints)
        targets = torch.as_tensor([r[2] for r in rows], device=device)
        idx = torch.arange(len(rows), device=device)
        v = _ragged_vote(vote, targets, cand, ~pad)                    # padding: -inf
        if pafs is not None and cfg.refine_paf > 0:
            top = _distinct_maxima(v, shells.table, int(cfg.complete_candidates),
                                   limbs.cpu().numpy())
            tc = cand[idx[:, None], top]
            anchor_pts = start[:, None].expand_as(tc)
            inwards = torch.as_tensor([r[1] == CMU14_LIMBS[r[3]][1] for r in rows],
                                      device=device)[:, None, None]   # anchor = 2nd joint
            a_pts = torch.where(inwards, tc, anchor_pts)
            b_pts = torch.where(inwards, anchor_pts, tc)
            ls = pafs.limb(limbs, a_pts, b_pts, int(cfg.refine_paf_samples))
            k = top[idx, (v[idx[:, None], top] + cfg.refine_paf * ls).argmax(1)]
            steps: tuple[float, ...] | None = tuple(cfg.refine_steps[1:])  # fine stages only
        else:
            k = v.argmax(1)
            steps = None
        found = _search(vote, targets, cand[idx, k], cfg, steps)
        ok, _ = _support(views, targets, found, cfg)
        return list(zip(found.double().cpu().numpy(), ok))

    def accept(rows: list[Row], results: list) -> None:
        for (p, _, target, _), (found, ok) in zip(rows, results):
            if not ok:
                continue
            others = np.delete(joints[:, target], p, axis=0)
            dist = np.linalg.norm(others - found, axis=-1)
            if np.any(dist[np.isfinite(dist)] < cfg.complete_exclusion):
                continue
            joints[p, target] = found
            scores[p, target] = float(cfg.refine_min_heat)

    _by_levels(joints, compute, accept)


def _complete_from_volume(volume: VolumeHeat, joints: np.ndarray, scores: np.ndarray,
                          cfg: DecodeConfig, device: torch.device) -> None:
    """Fill joints still missing (in place) at the volume heatmap's maximum on the shell around
    a found limb-tree neighbour, in `_by_levels` order."""
    shells = _Shells(cfg, device)
    cap = np.nextafter(float(cfg.refine_min_heat), 0.0)

    def compute(rows: list[Row]) -> list:
        _, cand, _, pad = _shell_candidates(shells, rows, joints)
        targets = torch.as_tensor([r[2] for r in rows], device=device)
        value, k = volume.at(targets, cand).masked_fill(pad, float("-inf")).max(1)
        found = cand[torch.arange(len(rows), device=device), k].double().cpu().numpy()
        return list(zip(found, value.cpu().numpy()))

    def accept(rows: list[Row], results: list) -> None:
        for (p, _, target, _), (found, value) in zip(rows, results):
            if value >= cfg.complete_volume_min_heat:
                joints[p, target] = found
                scores[p, target] = min(float(value), cap)

    _by_levels(joints, compute, accept)


def refine_joints(people: Sequence[Skeleton3D], heat: torch.Tensor,
                  project: MapProjector, cfg: DecodeConfig,
                  volume: torch.Tensor | None = None, grid: VoxelGrid | None = None,
                  paf: torch.Tensor | None = None) -> list[Skeleton3D]:
    """People with joints refined on (and completed from) the 2D heatmaps; see the module doc.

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
    vote = _Vote(views, vol, cfg)
    joints = np.stack([p.joints for p in people])                      # (P, 14, 3)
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
            best = _search(vote, types, start, cfg)
        ok, looked = _support(views, types, best, cfg)
        near = ((best - start).norm(dim=-1) <= cfg.refine_radius).cpu().numpy()
        accept = ok & near
        drop = (looked & ~accept) if cfg.refine_drop else np.zeros_like(accept)
        if cfg.refine_max_unsupported < 1.0:               # most joints lack multi-view support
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
    from_volume = np.zeros(joints.shape[:2], bool)                    # (P, 14)
    if cfg.complete:
        sub = np.nonzero(keep)[0]
        j_sub, s_sub = joints[sub], scores[sub]
        _complete(vote, views, j_sub, s_sub, cfg, dev, pafs)
        joints[sub] = j_sub
        supported = np.isfinite(joints[..., 0]).sum(-1)
        if cfg.complete_volume and vol is not None:
            seen = np.isfinite(j_sub[..., 0])
            _complete_from_volume(vol, j_sub, s_sub, cfg, dev)
            from_volume[sub] = np.isfinite(j_sub[..., 0]) & ~seen
        joints[sub], scores[sub] = j_sub, s_sub
    completed = supported - before
    guessed = np.isfinite(joints[..., 0]).sum(-1) - supported
    out = []
    for p, person in enumerate(people):
        if not keep[p] or supported[p] < cfg.min_joints:
            continue         # unsupported, or too few joints left (decoder rule; guesses not counted)
        extra = dict(person.extra, refined=int(refined[p]), completed=int(completed[p]),
                     from_volume=int(guessed[p]), dropped=int(dropped[p]),
                     volume_joints=[int(j) for j in np.flatnonzero(from_volume[p])])
        out.append(Skeleton3D(joints[p], scores[p], person.score, person.id, person.layout,
                              extra))
    return out
