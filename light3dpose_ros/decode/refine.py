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

All joints of all people are searched together (one grid_sample per stage); the volume is only
sampled at the search points, so the cost grows with people x joints x views, not with the grid.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ..config import DecodeConfig
from ..layout import CMU14_LIMBS, NOMINAL_LIMB_LENGTH, NUM_JOINTS
from ..model.unproject import PAD, map_grid, pad_maps
from ..model.voxels import VoxelGrid
from ..skeleton import Skeleton3D

_SHELL_DIRECTIONS = 200
_SHELL_STEP = 0.06           # metres between shell radii
_CANDIDATE_SPACING = 0.08    # metres between the shell points ranked with the PAFs


class _VolumeHeat:
    """Samples the network's 3D joint heatmaps (14, X, Y, Z) at world points (trilinear)."""

    def __init__(self, heat: torch.Tensor, grid: VoxelGrid) -> None:
        self.heat = heat[:NUM_JOINTS].float()[None]                    # (1, 14, X, Y, Z)
        dev = heat.device
        self.origin = torch.as_tensor(grid.origin, dtype=torch.float32, device=dev)
        self.scale = 2.0 / (grid.voxel_size * (torch.tensor(grid.shape, dtype=torch.float32,
                                                               device=dev) - 1))

    def at(self, joint: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """Heatmap of joint[k] at points[k] (K, M, 3) -> (K, M); 0 outside the grid."""
        K, M, _ = points.shape
        g = (points - self.origin) * self.scale - 1.0                  # align_corners=True
        # grid_sample's last axis is (W, H, D) = the volume's (Z, Y, X): reverse the order.
        out = F.grid_sample(self.heat, g.flip(-1).reshape(1, 1, 1, K * M, 3),
                            mode="bilinear", padding_mode="zeros", align_corners=True)
        out = out.reshape(NUM_JOINTS, K, M)
        return out[joint, torch.arange(K, device=points.device)]


class _Votes:
    """Samples the views' heatmaps of given joint types at given world points."""

    def __init__(self, heat: torch.Tensor, cams: dict[str, torch.Tensor],
                 prior: _VolumeHeat | None = None, prior_weight: float = 0.0) -> None:
        V, (h, w) = heat.shape[1], heat.shape[-2:]
        self.prior = prior if prior_weight > 0 else None
        self.prior_weight = float(prior_weight)
        self.hw = (h, w)
        self.padded = pad_maps(heat[0].float()).reshape(V * NUM_JOINTS, 1, h + 2 * PAD,
                                                        w + 2 * PAD)
        self.cams = {k: x.float() for k, x in cams.items()}
        self.V = V

    def per_view(self, joint: torch.Tensor, points: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor]:
        """Heatmap of joint[k] at points[k] (K, M, 3) per view -> values (V, K, M), 0 where
        unseen, and the seen mask (V, K, M). One bicubic grid_sample: each view's heatmaps are
        separate images and row k goes to its own slot of its joint type's image."""
        K, M, _ = points.shape
        c = self.cams
        grid, seen = map_grid(points.reshape(1, 1, -1, 3), c["K"], c["dist"], c["R"], c["t"],
                              c["map_to_image"], c["image_size"], self.hw)
        grid = grid.reshape(self.V, K, M, 2)
        jt = joint.cpu().numpy()
        types, tix = np.unique(jt, return_inverse=True)               # only the types asked for
        slot_np = np.zeros(K, dtype=np.int64)                          # rank among its type
        for t in range(len(types)):
            slot_np[tix == t] = np.arange(int((tix == t).sum()))
        slots = int(slot_np.max()) + 1 if K else 1
        slot = torch.as_tensor(slot_np, device=points.device)
        tix_t = torch.as_tensor(tix, device=points.device)
        U = len(types)
        images = self.padded.reshape(self.V, NUM_JOINTS, *self.padded.shape[1:])[
            :, torch.as_tensor(types, device=points.device)].reshape(self.V * U,
                                                                     *self.padded.shape[1:])
        batch = torch.full((self.V, U, slots, M, 2), -1e4, dtype=grid.dtype, device=grid.device)
        batch[:, tix_t, slot] = grid
        out = F.grid_sample(images, batch.reshape(self.V * U, 1, slots * M, 2), mode="bicubic",
                            padding_mode="zeros", align_corners=False)
        out = out.reshape(self.V, U, slots, M)[:, tix_t, slot]
        seen = seen.reshape(self.V, K, M)
        return out * seen, seen

    def vote(self, joint: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """Mean over the seeing views (K, M), plus the network's 3D heatmap as a prior weighted
        by prior_weight / (views seeing the point, at least 3) when a prior is given."""
        values, seen = self.per_view(joint, points)
        n = seen.sum(0).float()
        mean = values.sum(0) / n.clamp_min(1)
        if self.prior is None:
            return mean
        return mean + self.prior_weight / n.clamp_min(3) * self.prior.at(joint, points).clamp_min(0)


class _Pafs:
    """Scores candidate limbs on the views' 2D part-affinity fields (OpenPose's line integral)."""

    SAMPLES = 6                                                        # points along a segment

    def __init__(self, paf: torch.Tensor, cams: dict[str, torch.Tensor]) -> None:
        V, L, _, h, w = paf.shape[1:]
        self.hw, self.V, self.L = (h, w), V, L
        self.padded = pad_maps(paf[0].float().reshape(V, 2 * L, h, w))
        self.cams = {k: x.float() for k, x in cams.items()}

    def limb(self, limb: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """Limb type limb[k] from a[k] to b[k] (K, T, 3) -> (K, T): the mean over the views that
        see both ends of the mean PAF . unit(proj b - proj a) along the segment."""
        K, T, _ = a.shape
        n, S, c = K * T, self.SAMPLES, self.cams
        s = torch.linspace(0.0, 1.0, S, device=a.device)
        q = a[:, :, None] + s[None, None, :, None] * (b - a)[:, :, None]   # (K, T, S, 3)
        pts = torch.cat([a.reshape(-1, 3), b.reshape(-1, 3), q.reshape(-1, 3)])
        g, seen = map_grid(pts.reshape(1, 1, -1, 3), c["K"], c["dist"], c["R"], c["t"],
                           c["map_to_image"], c["image_size"], self.hw)
        g, seen = g.reshape(self.V, -1, 2), seen.reshape(self.V, -1)
        h, w = self.hw
        px = torch.tensor([(w + 2 * PAD) / 2, (h + 2 * PAD) / 2], device=a.device)
        d = (g[:, n:2 * n] - g[:, :n]) * px                              # map pixels (V, n, 2)
        u = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        out = F.grid_sample(self.padded, g[:, 2 * n:].reshape(self.V, 1, n * S, 2),
                            mode="bilinear", padding_mode="zeros", align_corners=False)
        out = out.reshape(self.V, 2 * self.L, n, S)
        lt, rows = limb.repeat_interleave(T), torch.arange(n, device=a.device)
        dot = (out[:, 2 * lt, rows] * u[..., :1] + out[:, 2 * lt + 1, rows] * u[..., 1:]).mean(-1)
        both = (seen[:, :n] & seen[:, n:2 * n]).float()
        return ((dot * both).sum(0) / both.sum(0).clamp_min(1)).reshape(K, T)


def _cube(points: int, step: float, device: torch.device) -> torch.Tensor:
    """(points^3, 3) offsets of a cube of `points` per side, `step` apart, centred at 0."""
    r = (torch.arange(points, device=device, dtype=torch.float32) - (points - 1) / 2) * step
    return torch.stack(torch.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)


def _shell(length: float, device: torch.device) -> torch.Tensor:
    """(M, 3) offsets on spheres of 0.5-1.5 x length (Fibonacci directions)."""
    i = np.arange(_SHELL_DIRECTIONS) + 0.5
    z = 1 - 2 * i / _SHELL_DIRECTIONS
    phi = np.pi * (1 + 5 ** 0.5) * i
    d = np.stack([np.sqrt(1 - z ** 2) * np.cos(phi), np.sqrt(1 - z ** 2) * np.sin(phi), z], -1)
    radii = np.arange(0.5 * length, 1.5 * length + 1e-9, _SHELL_STEP)
    return torch.as_tensor((radii[:, None, None] * d[None]).reshape(-1, 3), dtype=torch.float32,
                           device=device)


def _parabola(lo: torch.Tensor, mid: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Sub-step offset in [-0.5, 0.5] of a log-parabola through three samples."""
    eps = 1e-6
    a, b, c = (torch.log(x.clamp_min(eps)) for x in (lo, mid, hi))
    den = a - 2 * b + c
    off = torch.where(den < -1e-9, 0.5 * (a - c) / den, torch.zeros_like(den))
    return off.clamp(-0.5, 0.5)


def _search(votes: _Votes, joint: torch.Tensor, start: torch.Tensor, cfg: DecodeConfig,
            steps: Sequence[float] | None = None) -> torch.Tensor:
    """Coarse-to-fine maximum of the vote of joint[k] from start[k] (K, 3) -> (K, 3)."""
    rows = torch.arange(len(start), device=start.device)
    best, score, step = start, torch.zeros(len(start), device=start.device), 0.0
    for step in (cfg.refine_steps if steps is None else steps):
        cand = best[:, None] + _cube(int(cfg.refine_points), float(step), start.device)[None]
        s = votes.vote(joint, cand)
        k = s.argmax(1)
        best, score = cand[rows, k], s[rows, k]
    if step > 0:                                                       # log-parabola per axis
        eye = torch.eye(3, device=start.device) * float(step)
        around = torch.cat([best[:, None] - eye[None], best[:, None] + eye[None]], 1)
        s = votes.vote(joint, around)                                  # (K, 6)
        offset = torch.stack([_parabola(s[:, a], score, s[:, 3 + a]) for a in range(3)], -1)
        best = best + offset * float(step)
    return best


def _support(votes: _Votes, joint: torch.Tensor, points: torch.Tensor, cfg: DecodeConfig
             ) -> tuple[np.ndarray, np.ndarray]:
    """Per point (K, 3), as bool arrays: supported (>= refine_min_views views show the joint)
    and looked at (>= refine_drop_views views see the point: enough views that a missing second
    one is evidence against the joint, not an occlusion)."""
    values, seen = votes.per_view(joint, points[:, None])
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


def _distinct_maxima(score: torch.Tensor, points: torch.Tensor, count: int, spacing: float
                     ) -> torch.Tensor:
    """Indices (K, count) of the best points per row (K, M) that lie at least `spacing` apart
    (greedy non-maximum suppression), so that one strong peak does not fill every slot."""
    s = score.clone()
    out = []
    rows = torch.arange(len(s), device=s.device)
    for _ in range(min(count, s.shape[1])):
        k = s.argmax(1)
        out.append(k)
        near = (points - points[rows, k][:, None]).norm(dim=-1) < spacing
        s = s.masked_fill(near, float("-inf"))
    return torch.stack(out, 1)


_PARENT_LIMB = {b: limb for limb, (_, b) in enumerate(CMU14_LIMBS)}   # joint -> limb to it
_REFINE_CANDIDATES = 8       # distinct coarse maxima per decoded joint ranked with the PAFs


def _search_with_parent(votes: _Votes, pafs: _Pafs, joint: torch.Tensor, start: torch.Tensor,
                        bodies: np.ndarray, cfg: DecodeConfig) -> torch.Tensor:
    """`_search` whose coarse stage keeps `_REFINE_CANDIDATES` distinct maxima of the vote and
    picks among them by vote + refine_paf * the 2D PAF score of the limb from the joint's
    parent (bodies (K, 14, 3): each row's decoded person); then the fine stages from there."""
    rows = torch.arange(len(start), device=start.device)
    step = float(cfg.refine_steps[0])
    cand = start[:, None] + _cube(int(cfg.refine_points), step, start.device)[None]
    v = votes.vote(joint, cand)
    idx = _distinct_maxima(v, cand, _REFINE_CANDIDATES, 1.2 * step)
    top, score = cand[rows[:, None], idx], v[rows[:, None], idx]
    limb = np.array([_PARENT_LIMB.get(int(j), -1) for j in joint.cpu().numpy()])
    parent = bodies[np.arange(len(limb)), [CMU14_LIMBS[k][0] if k >= 0 else 0 for k in limb]]
    has = (limb >= 0) & np.isfinite(parent).all(-1)
    if has.any():
        h = torch.as_tensor(np.nonzero(has)[0], device=start.device)
        a_pts = torch.as_tensor(parent[has], dtype=torch.float32, device=start.device)
        ls = pafs.limb(torch.as_tensor(limb[has], device=start.device),
                       a_pts[:, None].expand(-1, idx.shape[1], 3), top[h])
        score = score.index_add(0, h, cfg.refine_paf * ls)
    best = top[rows, score.argmax(1)]
    return _search(votes, joint, best, cfg, tuple(cfg.refine_steps[1:]))


def _missing_rows(joints: np.ndarray, level: list[int], inwards: bool
                  ) -> list[tuple[int, int, int, int]]:
    """(person, anchor, target, limb) for every limb of `level` whose anchor joint is found and
    whose target is missing (anchor = the limb's first joint outwards, its second inwards)."""
    rows = []
    for limb in level:
        a, b = CMU14_LIMBS[limb]
        anchor, target = (b, a) if inwards else (a, b)
        have = np.isfinite(joints[:, anchor, 0]) & ~np.isfinite(joints[:, target, 0])
        rows += [(int(p), anchor, target, limb) for p in np.nonzero(have)[0]]
    return rows


def _shell_candidates(shells: list[torch.Tensor], rows: list[tuple[int, int, int, int]],
                      joints: np.ndarray, device: torch.device
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """Anchor points (K, 3) and the shell points around them (K, M, 3) of each row's limb
    (shorter shells padded by repeating their points)."""
    M = max(len(shells[r[3]]) for r in rows)
    offs = torch.stack([shells[r[3]][torch.arange(M, device=device) % len(shells[r[3]])]
                        for r in rows])
    start = torch.as_tensor(np.stack([joints[r[0], r[1]] for r in rows]), dtype=torch.float32,
                            device=device)
    return start, start[:, None] + offs


def _complete(votes: _Votes, joints: np.ndarray, scores: np.ndarray, cfg: DecodeConfig,
              device: torch.device, pafs: _Pafs | None = None) -> None:
    """Fill missing joints (in place) from found limb-tree neighbours: outwards from the neck
    level by level, then inwards (a wrist finds its elbow), all people and limbs of a level in
    one search. With `pafs`, the `complete_candidates` best shell points by vote are re-ranked
    by vote + refine_paf * the limb's 2D PAF score to the neighbour (which of two wrists
    belongs to this elbow)."""
    shells = [_shell(length, device) for length in NOMINAL_LIMB_LENGTH]
    order = [(lv, False) for lv in _LEVELS] + [(lv, True) for lv in reversed(_LEVELS)]
    for level, inwards in order:
        missing = _missing_rows(joints, level, inwards)
        if not missing:
            continue
        start, cand = _shell_candidates(shells, missing, joints, device)
        people = [r[0] for r in missing]
        targets = [r[2] for r in missing]
        limbs = [r[3] for r in missing]
        jt = torch.as_tensor(targets, device=device)
        rows = torch.arange(len(people), device=device)
        v = votes.vote(jt, cand)
        if pafs is not None and cfg.refine_paf > 0:
            top = _distinct_maxima(v, cand, int(cfg.complete_candidates), _CANDIDATE_SPACING)
            tc = cand[rows[:, None], top]
            anchor_pts = start[:, None].expand_as(tc)
            a_pts, b_pts = (tc, anchor_pts) if inwards else (anchor_pts, tc)
            ls = pafs.limb(torch.as_tensor(limbs, device=device), a_pts, b_pts)
            k = top[rows, (v[rows[:, None], top] + cfg.refine_paf * ls).argmax(1)]
            steps = tuple(cfg.refine_steps[1:])    # stay at the chosen peak: fine stages only
        else:
            k = v.argmax(1)
            steps = None
        found = _search(votes, jt, cand[rows, k], cfg, steps)
        ok, _ = _support(votes, jt, found, cfg)
        found_np = found.double().cpu().numpy()
        for row, (p, target) in enumerate(zip(people, targets)):
            if not ok[row]:
                continue
            others = np.delete(joints[:, target], p, axis=0)
            dist = np.linalg.norm(others - found_np[row], axis=-1)
            if np.any(dist[np.isfinite(dist)] < cfg.complete_exclusion):
                continue
            joints[p, target] = found_np[row]
            scores[p, target] = float(cfg.refine_min_heat)


def _complete_from_volume(volume: _VolumeHeat, joints: np.ndarray, scores: np.ndarray,
                          cfg: DecodeConfig, device: torch.device) -> None:
    """Fill joints still missing (in place) at the volume heatmap's maximum on the shell around
    a found limb-tree neighbour, in the same level order as `_complete`."""
    shells = [_shell(length, device) for length in NOMINAL_LIMB_LENGTH]
    order = [(lv, False) for lv in _LEVELS] + [(lv, True) for lv in reversed(_LEVELS)]
    cap = np.nextafter(float(cfg.refine_min_heat), 0.0)
    for level, inwards in order:
        rows = _missing_rows(joints, level, inwards)
        if not rows:
            continue
        start, cand = _shell_candidates(shells, rows, joints, device)
        jt = torch.as_tensor([r[2] for r in rows], device=device)
        value, k = volume.at(jt, cand).max(1)
        found = cand[torch.arange(len(rows), device=device), k].double().cpu().numpy()
        value_np = value.cpu().numpy()
        for row, (p, _, target, _) in enumerate(rows):
            if value_np[row] >= cfg.complete_volume_min_heat:
                joints[p, target] = found[row]
                scores[p, target] = min(float(value_np[row]), cap)


def refine_joints(people: Sequence[Skeleton3D], heat: torch.Tensor,
                  cams: dict[str, torch.Tensor], cfg: DecodeConfig,
                  volume: torch.Tensor | None = None, grid: VoxelGrid | None = None,
                  paf: torch.Tensor | None = None) -> list[Skeleton3D]:
    """People with joints refined on (and completed from) the 2D heatmaps; see the module doc.

    heat (1, V, 14, h, w) the views' heatmaps; cams the camera tensors of `unproject_views`;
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
    vol = _VolumeHeat(volume, grid) if volume is not None and grid is not None else None
    pafs_obj = _Pafs(paf, cams) if paf is not None else None
    votes = _Votes(heat, cams, vol, cfg.refine_prior)
    joints = np.stack([p.joints for p in people])                      # (P, 14, 3)
    scores = np.stack([p.joint_scores for p in people])
    pi, ji = np.nonzero(np.isfinite(joints).all(-1))
    keep = np.ones(len(people), bool)
    refined = np.zeros(len(people), int)
    dropped = np.zeros(len(people), int)
    if len(pi):
        start = torch.as_tensor(joints[pi, ji], dtype=torch.float32, device=dev)
        jt = torch.as_tensor(ji, device=dev)
        if pafs_obj is not None and cfg.refine_paf > 0:
            best = _search_with_parent(votes, pafs_obj, jt, start, joints[pi], cfg)
        else:
            best = _search(votes, jt, start, cfg)
        ok, looked = _support(votes, jt, best, cfg)
        near = ((best - start).norm(dim=-1) <= cfg.refine_radius).cpu().numpy()
        accept = ok & near
        drop = (looked & ~accept) if cfg.refine_drop else np.zeros_like(accept)
        unsupported = looked & ~ok
        moved = best.double().cpu().numpy()
        for p in range(len(people)):
            mine = pi == p
            if cfg.refine_max_unsupported < 1.0 and \
                    unsupported[mine].mean() > cfg.refine_max_unsupported:
                keep[p] = False                    # most joints lack multi-view 2D support
            joints[p, ji[mine & accept]] = moved[mine & accept]
            gone = ji[mine & drop]
            joints[p, gone], scores[p, gone] = np.nan, 0.0
            refined[p], dropped[p] = int((mine & accept).sum()), len(gone)
    before = np.isfinite(joints[..., 0]).sum(-1)
    supported = before
    from_volume = np.zeros(joints.shape[:2], bool)                    # (P, 14)
    if cfg.complete:
        sub = np.nonzero(keep)[0]
        j_sub, s_sub = joints[sub], scores[sub]
        _complete(votes, j_sub, s_sub, cfg, dev, pafs_obj)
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
