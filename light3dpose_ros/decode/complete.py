"""Completion: joints the decoder left out, searched around their found limb-tree neighbours.

`complete_from_views` searches shells of 0.5-1.5 x the limb's nominal length around the
neighbour for the vote's maximum (ranked with the 2D PAFs when given) and keeps a point that
two views support; `complete_from_volume` takes the network's 3D heatmap maximum on the same
shells for a joint still missing (a guess, scored below `refine_min_heat`). Both fill rows in
`_by_levels` order: outwards from the neck, then inwards (docs/refine.md).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np
import torch

from ..config import DecodeConfig
from ..layout import CMU14_LIMBS, NOMINAL_LIMB_LENGTH
from .sampling import ViewHeat, ViewPafs, VolumeHeat
from .search import Vote, distinct_maxima, neighbours, search, support

Row = tuple[int, int, int, int]
"""A completion row: (person, anchor joint, target joint, limb)."""


@lru_cache(maxsize=64)
def _shell_offsets(length: float, radii: tuple[float, float], step: float, directions: int) -> np.ndarray:
    """(M, 3) offsets on spheres of radii[0]-radii[1] x length, `step` apart (Fibonacci
    directions)."""
    i = np.arange(directions) + 0.5
    z = 1 - 2 * i / directions
    phi = np.pi * (1 + 5**0.5) * i
    d = np.stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z], -1)
    r = np.arange(radii[0] * length, radii[1] * length + 1e-9, step)
    return (r[:, None, None] * d[None]).reshape(-1, 3).astype(np.float32)


@lru_cache(maxsize=8)
def shell_tables(
    radii: tuple[float, float], step: float, directions: int, spacing: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every limb's shell offsets (13, M, 3), padded by repeating their points, their sizes
    (13,) and their neighbour tables (13, M, Q) for `spacing`."""
    shells = [_shell_offsets(length, radii, step, directions) for length in NOMINAL_LIMB_LENGTH]
    size = np.array([len(s) for s in shells])
    M = int(size.max())
    tabs = [neighbours(s, spacing, M) for s in shells]
    table = np.full((len(tabs), M, max(t.shape[1] for t in tabs)), M, dtype=np.int64)
    for k, t in enumerate(tabs):
        table[k, :, : t.shape[1]] = t
    return np.stack([s[np.arange(M) % len(s)] for s in shells]), size, table


class _Shells:
    """The shells of `shell_tables` for a config, as tensors on a device."""

    def __init__(self, cfg: DecodeConfig, device: torch.device) -> None:
        offsets, self.size, table = shell_tables(
            (float(cfg.complete_shell[0]), float(cfg.complete_shell[1])),
            float(cfg.complete_shell_step),
            int(cfg.complete_shell_directions),
            float(cfg.complete_candidate_spacing),
        )
        self.offsets = torch.as_tensor(offsets, device=device)  # (13, M, 3)
        self.table = table  # (13, M, Q) numpy
        self.device = device


def _tree_levels() -> list[list[int]]:
    """CMU14_LIMBS grouped by depth from the neck (no two limbs of a level share a joint)."""
    depth = {0: 0}
    levels: list[list[int]] = []
    for limb, (a, b) in enumerate(CMU14_LIMBS):  # tree order: parent first
        depth[b] = depth[a] + 1
        while len(levels) < depth[b]:
            levels.append([])
        levels[depth[b] - 1].append(limb)
    return levels


_LEVELS = _tree_levels()
_PHASES = (([lv for lv in _LEVELS], False), ([lv for lv in reversed(_LEVELS)], True))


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


def _by_levels(
    joints: np.ndarray, compute: Callable[[list[Row]], list], accept: Callable[[list[Row], list], None]
) -> None:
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
                    (lv, True) for lv in _PHASES[1][0] if phase == 0
                ]
                todo = [r for lv, inw in later for r in _missing_rows(joints, lv, inw) if r not in done]
                done.update(zip(todo, compute(todo)))
            accept(rows, [done[r] for r in rows])


def _shell_candidates(
    shells: _Shells, rows: list[Row], joints: np.ndarray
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


def _ragged_vote(vote: Vote, types: torch.Tensor, points: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """The vote of rows (K, M, 3) at their valid points only (K, M) (shells of different
    sizes), -inf elsewhere: each valid point is scored as a row of its own."""
    rows, cols = torch.nonzero(valid, as_tuple=True)
    out = torch.full(valid.shape, float("-inf"), device=points.device)
    out[rows, cols] = vote(types[rows], points[rows, cols][:, None])[:, 0]
    return out


def complete_from_views(
    vote: Vote,
    views: ViewHeat,
    joints: np.ndarray,
    scores: np.ndarray,
    cfg: DecodeConfig,
    device: torch.device,
    pafs: ViewPafs | None = None,
) -> None:
    """Fill missing joints (in place) from found limb-tree neighbours, in `_by_levels` order.
    With `pafs`, the `complete_candidates` best shell points by vote are re-ranked by vote +
    refine_paf * the limb's 2D PAF score to the neighbour (which of two wrists belongs to this
    elbow)."""
    shells = _Shells(cfg, device)

    def compute(rows: list[Row]) -> list:
        start, cand, limbs, pad = _shell_candidates(shells, rows, joints)
        targets = torch.as_tensor([r[2] for r in rows], device=device)
        idx = torch.arange(len(rows), device=device)
        v = _ragged_vote(vote, targets, cand, ~pad)  # padding: -inf
        if pafs is not None and cfg.refine_paf > 0:
            top = distinct_maxima(v, shells.table, int(cfg.complete_candidates), limbs.cpu().numpy())
            tc = cand[idx[:, None], top]
            anchor_pts = start[:, None].expand_as(tc)
            inwards = torch.as_tensor([r[1] == CMU14_LIMBS[r[3]][1] for r in rows], device=device)[
                :, None, None
            ]  # anchor = 2nd joint
            a_pts = torch.where(inwards, tc, anchor_pts)
            b_pts = torch.where(inwards, anchor_pts, tc)
            ls = pafs.limb(limbs, a_pts, b_pts, int(cfg.refine_paf_samples))
            k = top[idx, (v[idx[:, None], top] + cfg.refine_paf * ls).argmax(1)]
            steps: tuple[float, ...] | None = tuple(cfg.refine_steps[1:])  # fine stages only
        else:
            k = v.argmax(1)
            steps = None
        found = search(vote, targets, cand[idx, k], cfg, steps)
        ok, _ = support(views, targets, found, cfg)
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


def complete_from_volume(
    volume: VolumeHeat, joints: np.ndarray, scores: np.ndarray, cfg: DecodeConfig, device: torch.device
) -> None:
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
