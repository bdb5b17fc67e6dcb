"""OpenPose's skeleton assembly in 3D (paper section 3.3.3).

For every limb of CMU14_LIMBS, every (first-joint peak, second-joint peak) pair is scored by the
line integral of that limb's 3D PAF along the segment: the mean over `paf_samples` points of
PAF(p) . unit(b - a), sampled trilinearly (all pairs of all limbs in one grid_sample). Pairs longer
than `max_limb_length` (never sampled) or scoring below `paf_threshold` (0.2) are dropped; the rest are matched
greedily by score (each peak used once per limb). Limbs are taken in tree order from the neck, so
a limb extends the person that already owns its first joint, or starts a new fragment. People
with at least `min_joints` joints (8: "more than 7") and a score of at least `min_score` are
kept. At most `max_peaks` peaks per
joint type (the strongest) enter, which bounds the time on noisy (untrained) outputs.

Person score = (sum of its joint peak scores + sum of its limb scores) / (14 + 13): in [0, 1] for
well-formed outputs and lower for incomplete people.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from ..config import DecodeConfig
from ..layout import CMU14_LIMBS, NUM_JOINTS, NUM_LIMBS
from ..model.voxels import VoxelGrid
from ..types import Skeleton3D
from .peaks import Peaks, find_peaks


def sample_volume(volume: torch.Tensor, grid: VoxelGrid, points: np.ndarray) -> np.ndarray:
    """Trilinear samples of volume (C, X, Y, Z) at world points (M, 3) -> (C, M); 0 outside."""
    if len(points) == 0:
        return np.zeros((volume.shape[0], 0))
    idx = torch.as_tensor(grid.world_to_index(points), dtype=torch.float32, device=volume.device)
    dims = torch.tensor(volume.shape[1:], dtype=torch.float32, device=volume.device)
    norm = 2.0 * idx / (dims - 1).clamp_min(1) - 1.0  # align_corners=True
    g = norm.flip(-1).reshape(1, 1, 1, -1, 3)  # grid_sample wants z, y, x
    out = F.grid_sample(volume[None].float(), g, mode="bilinear", padding_mode="zeros", align_corners=True)
    return out.reshape(volume.shape[0], -1).double().cpu().numpy()


_LIMB_A = np.array([a for a, _ in CMU14_LIMBS])
_LIMB_B = np.array([b for _, b in CMU14_LIMBS])


def trilinear(volume: np.ndarray, channel: np.ndarray, index: np.ndarray, count: int) -> np.ndarray:
    """Trilinear samples of channels channel[i] .. channel[i] + count - 1 of volume (C, X, Y,
    Z) at voxel indices index (n, 3) -> (n, count); 0 beyond the grid (grid_sample's zeros
    padding, align_corners=True). In numpy on the points' own channels (CPU grid_sample is not
    vectorized in 3D and samples every channel of a batch item), axis by axis on (2, n) arrays."""
    lo = np.floor(index).astype(np.int64).T  # (3, n)
    frac = index.T - lo
    w, at = [], []
    for axis, size in enumerate(volume.shape[1:]):
        pos = lo[axis] + np.array([[0], [1]])  # (2, n) corners
        wa = np.empty(pos.shape)
        wa[0], wa[1] = 1.0 - frac[axis], frac[axis]
        wa *= (pos >= 0) & (pos < size)
        w.append(wa)
        at.append(np.minimum(np.maximum(pos, 0), size - 1))
    _, _, Y, Z = volume.shape
    weight = (w[0][:, None, None] * w[1][None, :, None] * w[2][None, None]).reshape(8, -1)
    lin = ((at[0][:, None, None] * Y + at[1][None, :, None]) * Z + at[2][None, None]).reshape(8, -1)
    ch = (channel[None] + np.arange(count)[:, None]) * (volume[0].size)  # (count, n)
    values = volume.reshape(-1)[ch[:, None] + lin[None]]  # (count, 8, n)
    return np.einsum("ckn,kn->nc", values, weight)


def limb_scores(paf: torch.Tensor, grid: VoxelGrid, peaks: Peaks, cfg: DecodeConfig) -> list[np.ndarray]:
    """Per limb an (n_a, n_b) matrix of PAF line integrals (-inf where too long or degenerate).

    Only pairs within max_limb_length are sampled, all limbs at once (each point on its own
    limb's 3 channels, `trilinear`). The pairs of all limbs are found at once on the peaks
    padded to the largest count (NaN: never near)."""
    t = np.linspace(0.0, 1.0, cfg.paf_samples)
    S = len(t)
    counts = np.array([len(p[0]) for p in peaks])
    N = max(1, int(counts.max()))
    pos = np.full((NUM_JOINTS, N, 3), np.nan)
    for j, (p, _) in enumerate(peaks):
        pos[j, : len(p)] = p
    a, b = pos[_LIMB_A], pos[_LIMB_B]  # (13, N, 3)
    d = b[:, None] - a[:, :, None]  # (13, N_a, N_b, 3)
    length = np.sqrt(np.einsum("lijk,lijk->lij", d, d))
    with np.errstate(invalid="ignore"):
        near = (length <= cfg.max_limb_length) & (length > 1e-9)
    li, ia, ib = np.nonzero(near)  # sorted by limb
    dk = d[li, ia, ib]  # (k, 3) candidates
    unit = dk / length[li, ia, ib, None]
    seg = (a[li, ia][:, None] + t[None, :, None] * dk[:, None]).reshape(-1, 3)  # (k S, 3)
    vol = paf.detach().float().cpu().numpy()
    v = trilinear(vol, np.repeat(3 * li, S), grid.world_to_index(seg), 3).reshape(-1, S, 3)
    score = np.full((NUM_LIMBS, N, N), -np.inf)
    score[li, ia, ib] = np.einsum("ksc,kc->k", v, unit) / S
    return [score[l, : counts[ja], : counts[jb]] for l, (ja, jb) in enumerate(CMU14_LIMBS)]


def greedy_pairs(score: np.ndarray, threshold: float) -> list[tuple[int, int, float]]:
    """Greedy one-to-one matching by decreasing score, keeping scores >= threshold."""
    ia, ib = np.nonzero(score >= threshold)
    order = np.argsort(-score[ia, ib], kind="stable")
    used_a, used_b, pairs = set(), set(), []
    for k in order:
        a, b = int(ia[k]), int(ib[k])
        if a not in used_a and b not in used_b:
            used_a.add(a)
            used_b.add(b)
            pairs.append((a, b, float(score[a, b])))
    return pairs


def assemble(peaks: Peaks, scores: list[np.ndarray], cfg: DecodeConfig) -> list[Skeleton3D]:
    """Grow people along the limb tree; keep those with >= cfg.min_joints joints."""
    people: list[np.ndarray] = []  # per person (14,) peak index, -1 = none
    limb_sum: list[float] = []
    owner: list[dict[int, int]] = [dict() for _ in range(NUM_JOINTS)]  # peak -> person
    for l, (ja, jb) in enumerate(CMU14_LIMBS):
        for a, b, s in greedy_pairs(scores[l], cfg.paf_threshold):
            p = owner[ja].get(a)
            if b in owner[jb] or (p is not None and people[p][jb] >= 0):
                continue
            if p is None:
                p = len(people)
                people.append(np.full(NUM_JOINTS, -1))
                limb_sum.append(0.0)
                people[p][ja] = a
                owner[ja][a] = p
            people[p][jb] = b
            owner[jb][b] = p
            limb_sum[p] += s
    if not people:
        return []
    sel = np.stack(people)  # (P, 14)
    found = sel >= 0
    start = np.cumsum([0] + [len(pk[1]) for pk in peaks[:-1]])  # each joint's first peak
    at = np.where(found, start + sel, 0)
    pos = np.concatenate([pk[0].reshape(-1, 3) for pk in peaks] + [np.zeros((1, 3))])
    val = np.concatenate([pk[1] for pk in peaks] + [np.zeros(1)])
    joints_all = np.where(found[..., None], pos[at], np.nan)
    scores_all = np.where(found, val[at], 0.0)
    out = []
    for i in np.flatnonzero(found.sum(1) >= cfg.min_joints):
        score = (scores_all[i].sum() + limb_sum[i]) / (NUM_JOINTS + NUM_LIMBS)
        if score < cfg.min_score:
            continue
        out.append(Skeleton3D(joints_all[i], scores_all[i], float(score)))
    out.sort(key=lambda s: -s.score)
    return out


def decode(
    volume_out: torch.Tensor, grid: VoxelGrid, cfg: DecodeConfig | None = None, subvoxel: bool = True
) -> list[Skeleton3D]:
    """Network output (14 + 39, X, Y, Z) -> people (missing joints NaN), best score first."""
    cfg = cfg or DecodeConfig()
    if volume_out.ndim != 4 or volume_out.shape[0] != NUM_JOINTS + 3 * NUM_LIMBS:
        raise ValueError(
            f"decode: expected ({NUM_JOINTS + 3 * NUM_LIMBS}, X, Y, Z), got {tuple(volume_out.shape)}"
        )
    volume_out = volume_out.detach().float()
    peaks = [
        (p[: cfg.max_peaks], s[: cfg.max_peaks])
        for p, s in find_peaks(volume_out[:NUM_JOINTS], grid, cfg, subvoxel)
    ]
    scores = limb_scores(volume_out[NUM_JOINTS:], grid, peaks, cfg)
    return assemble(peaks, scores, cfg)
