"""Tracking metrics: CLEAR-MOT (MOTA, MOTP, id switches, fragmentations), IDF1, jitter and lag."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from ...types import Skeleton3D
from .scenes import Sequence

MATCH_THRESHOLD = 0.5  # metres: a hypothesis farther than this from a GT person is not it
LAG_RANGE = np.arange(-2.0, 3.0001, 0.05)  # frames searched for the lag


def _dist(hyp: np.ndarray, gt: np.ndarray) -> float:
    ok = np.all(np.isfinite(hyp), axis=1)
    return float(np.linalg.norm(hyp[ok] - gt[ok], axis=1).mean()) if ok.any() else math.inf


@dataclass
class MotResult:
    """CLEAR-MOT counts, IDF1 and the per-frame GT <- hypothesis correspondences."""

    frames: int = 0
    gt: int = 0
    fn: int = 0
    fp: int = 0
    idsw: int = 0
    idsw_after_gap: int = 0  # switches after the GT person was unmatched > gap frames
    frag: int = 0
    idf1: float = 0.0
    motp: float = 0.0
    matches: list[dict[int, int]] = field(default_factory=list)  # per frame: gt -> hyp id

    @property
    def mota(self) -> float:
        return 1.0 - (self.fn + self.fp + self.idsw) / max(self.gt, 1)


def clear_mot(seq: Sequence, outputs: list[list[Skeleton3D]], gap_frames: int) -> MotResult:
    """CLEAR-MOT (Bernardin & Stiefelhagen 2008) with continuity-first matching, plus IDF1."""
    res = MotResult(frames=len(outputs))
    last_id: dict[int, int] = {}
    last_seen: dict[int, int] = {}
    tracked_before: dict[int, bool] = {}
    dist_sum, dist_n = 0.0, 0
    pair_counts: dict[tuple[int, int], int] = {}
    hyp_total = 0
    for k, hyps in enumerate(outputs):
        gts = [p for p in range(seq.gt.shape[1]) if seq.present[k, p]]
        res.gt += len(gts)
        hyp_total += len(hyps)
        by_id = {h.id: h for h in hyps}
        d = {(p, h.id): _dist(h.joints, seq.gt[k, p]) for p in gts for h in hyps}
        match: dict[int, int] = {}
        for p in gts:  # keep last frame's correspondence when still valid
            h = res.matches[-1].get(p) if res.matches else None
            if h is not None and h in by_id and d[(p, h)] < MATCH_THRESHOLD:
                match[p] = h
        rest_g = [p for p in gts if p not in match]
        rest_h = [h.id for h in hyps if h.id not in match.values()]
        if rest_g and rest_h:
            cost = np.array(
                [[d[(p, h)] if d[(p, h)] < MATCH_THRESHOLD else 1e6 for h in rest_h] for p in rest_g]
            )
            for r, c in zip(*linear_sum_assignment(cost)):
                if cost[r, c] < 1e6:
                    match[rest_g[r]] = rest_h[c]
        for p in gts:
            if p in match:
                h = match[p]
                if p in last_id and last_id[p] != h:
                    res.idsw += 1
                    if k - last_seen[p] > gap_frames:
                        res.idsw_after_gap += 1
                if tracked_before.get(p) is False:
                    res.frag += 1
                last_id[p], last_seen[p], tracked_before[p] = h, k, True
                dist_sum += d[(p, h)]
                dist_n += 1
            else:
                res.fn += 1
                if p in tracked_before:
                    tracked_before[p] = False
        res.fp += len(hyps) - len(match)
        res.matches.append(match)
        for p in gts:
            for hyp in hyps:
                if d[(p, hyp.id)] < MATCH_THRESHOLD:
                    pair_counts[(p, hyp.id)] = pair_counts.get((p, hyp.id), 0) + 1
    res.motp = dist_sum / max(dist_n, 1)
    res.idf1 = _idf1(pair_counts, res.gt, hyp_total)
    return res


def _idf1(pair_counts: dict[tuple[int, int], int], gt_total: int, hyp_total: int) -> float:
    """IDF1 (Ristani et al. 2016): the best one-to-one GT <-> track mapping over the sequence."""
    if not pair_counts or gt_total + hyp_total == 0:
        return 0.0
    gts = sorted({p for p, _ in pair_counts})
    hyps = sorted({h for _, h in pair_counts})
    gain = np.zeros((len(gts), len(hyps)))
    for (p, h), n in pair_counts.items():
        gain[gts.index(p), hyps.index(h)] = n
    rows, cols = linear_sum_assignment(-gain)
    return 2.0 * gain[rows, cols].sum() / (gt_total + hyp_total)


@dataclass
class SmoothStats:
    jitter: float  # mean |x[t+1] - 2 x[t] + x[t-1]| of the output (metres / frame^2)
    jitter_err: float  # the same of (output - GT): the noise part of the jitter
    mpjpe: float  # mean joint error vs GT (metres)
    lag: float  # frames: shift of GT that best explains the output


def smooth_stats(seq: Sequence, outputs: list[list[Skeleton3D]], mot: MotResult) -> SmoothStats:
    """Jitter, error and lag over the output tracks matched to GT (runs of consecutive frames)."""
    acc, acc_err, err = [], [], []
    tracks: dict[tuple[int, int], list[tuple[int, np.ndarray]]] = {}
    for k, hyps in enumerate(outputs):
        by_id = {h.id: h for h in hyps}
        for p, h in mot.matches[k].items():
            tracks.setdefault((p, h), []).append((k, by_id[h].joints))
            err.append(np.linalg.norm(by_id[h].joints - seq.gt[k, p], axis=1))
    lag_pairs: list[tuple[int, int, np.ndarray]] = []
    for (p, _), items in tracks.items():
        for (k0, x0), (k1, x1), (k2, x2) in zip(items, items[1:], items[2:]):
            if k2 - k0 != 2:
                continue
            acc.append(np.linalg.norm(x2 - 2 * x1 + x0, axis=1))
            e0, e1, e2 = x0 - seq.gt[k0, p], x1 - seq.gt[k1, p], x2 - seq.gt[k2, p]
            acc_err.append(np.linalg.norm(e2 - 2 * e1 + e0, axis=1))
        lag_pairs.extend((p, k, x) for k, x in items)
    return SmoothStats(_nanmean(acc), _nanmean(acc_err), _nanmean(err), _lag(seq, lag_pairs))


def _nanmean(rows: list[np.ndarray]) -> float:
    if not rows:
        return math.nan
    vals = np.concatenate(rows)
    return float(np.nanmean(vals)) if np.isfinite(vals).any() else math.nan


def _lag(seq: Sequence, pairs: list[tuple[int, int, np.ndarray]]) -> float:
    """Frames L minimising the mean error between output(t) and GT(t - L) (GT interpolated)."""
    if not pairs:
        return math.nan
    frames = seq.gt.shape[0]
    person = np.array([p for p, _, _ in pairs])
    k = np.array([k for _, k, _ in pairs], dtype=np.float64)
    x = np.stack([x for _, _, x in pairs])  # (N, 14, 3)
    best, best_err = math.nan, math.inf
    for lag in LAG_RANGE:
        t = k - lag
        ok = (t >= 0) & (t <= frames - 1)
        if not ok.any():
            continue
        i = np.minimum(t[ok].astype(np.int64), frames - 2)
        f = (t[ok] - i)[:, None, None]
        g = (1 - f) * seq.gt[i, person[ok]] + f * seq.gt[i + 1, person[ok]]
        e = np.linalg.norm(x[ok] - g, axis=-1)  # (n, 14), NaN = missing
        err = float(np.nanmean(e)) if np.isfinite(e).any() else math.inf
        if err < best_err:
            best, best_err = float(lag), err
    return best
