"""Tracking benchmark on synthetic walking sequences: CLEAR-MOT, IDF1, jitter and lag.

`light3dpose eval --tracking` calls `run_tracking_eval(args)`. Each sequence is ground-truth
walking people (a small gait model: legs, arms, bobbing, on straight or curved paths) turned into
decoder-like output: per-joint noise (more at wrists and ankles), missing joints, rare gross joint
errors, missed detections and false-positive partial skeletons. The same detections go through
the tracker twice, smoothing off ("raw") and on ("smoothed"), so the association is identical and
only the filter differs.

Scenarios: `walk` (3 people, always > 0.5 m apart), `cross` (paths crossing, people > 0.5 m
apart), `pass_close` (two people passing 0.3 m apart), `leave_reenter` (one person walks out of
the space and comes back: a new id is expected), `occlusion` (one person undetected for 4 frames).
Goals (issue 8): 0 id switches where people stay > 0.5 m apart, jitter at least halved, <= 1 frame
of lag.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..config import TrackerConfig
from ..layout import NUM_JOINTS
from ..synth.walkers import Walker
from ..types import Skeleton3D
from ..tracker import Tracker

if TYPE_CHECKING:
    from .plots import ErrorTrace, TrackingPanel

MATCH_THRESHOLD = 0.5      # metres: a hypothesis farther than this from a GT person is not it
SPACE_HALF = 3.0           # metres: people with |x| or |y| beyond this are outside the space
EXTREMITIES = (4, 7, 10, 13)   # wrists and ankles: noisier and missed more often
LAG_RANGE = np.arange(-2.0, 3.0001, 0.05)   # frames searched for the lag

# Detector-like noise (metres, probabilities per joint / per person-frame / per frame).
@dataclass
class NoiseModel:
    sigma: float = 0.02              # per-axis joint noise
    sigma_extremity: float = 0.03    # wrists and ankles
    drop_joint: float = 0.02
    drop_extremity: float = 0.08
    gross_error: float = 0.01        # a joint displaced by 0.15-0.3 m
    miss_person: float = 0.03
    false_positives: float = 0.05    # expected ghosts per frame


@dataclass
class Scenario:
    name: str
    walkers: list[Walker]
    seconds: float
    hidden: dict[int, tuple[int, int]] = field(default_factory=dict)  # person -> frames [a, b)
    note: str = ""


def scenarios() -> list[Scenario]:
    """The fixed benchmark sequences (positions in metres, space |x|, |y| <= 3 m)."""
    return [
        Scenario("walk", [Walker([(-2.5, -1.5), (2.5, -1.5)], 1.3, 1.80),
                          Walker([(2.5, 0.2), (-2.5, 0.2)], 1.1, 1.65, phase0=1.0),
                          Walker([(-2, 1.8), (0, 2.4), (2, 1.8), (0, 1.2), (-2, 1.8)], 1.0, 1.70,
                                 phase0=2.0)], 9.0, note="3 people, > 0.5 m apart"),
        Scenario("cross", [Walker([(-2.5, 0.0), (2.5, 0.0)], 1.3, 1.75),
                           Walker([(0.0, -2.5), (0.0, 2.5)], 1.2, 1.60, start=1.2, phase0=0.5),
                           Walker([(2.0, 2.0), (-2.0, -2.0)], 1.0, 1.85, start=3.0, phase0=2.5)],
                 9.0, note="paths cross, people > 0.5 m apart"),
        Scenario("pass_close", [Walker([(-2.5, 0.15), (2.5, 0.15)], 1.3, 1.75),
                                Walker([(2.5, -0.15), (-2.5, -0.15)], 1.3, 1.70, phase0=1.5)],
                 5.0, note="two people pass 0.3 m apart"),
        Scenario("leave_reenter", [Walker([(0.0, -1.0), (4.2, -1.0), (4.2, 1.0), (0.0, 1.0)],
                                          1.3, 1.75),
                                   Walker([(-2.0, -2.0), (-2.0, 2.0)], 0.8, 1.65, phase0=1.0)],
                 9.0, note="one leaves the space for ~2.5 s (new id expected)"),
        Scenario("occlusion", [Walker([(-2.5, -0.8), (2.5, -0.8)], 1.2, 1.75),
                               Walker([(2.5, 0.8), (-2.5, 0.8)], 1.0, 1.65, phase0=1.0)],
                 6.0, hidden={0: (30, 34)}, note="one undetected for 4 frames"),
    ]


@dataclass
class Sequence:
    """GT joints (T, P, 14, 3), presence (T, P) inside the space, detections per frame."""

    name: str
    stamps_ns: np.ndarray
    gt: np.ndarray
    present: np.ndarray
    detections: list[list[Skeleton3D]]
    min_separation: float
    note: str


def _inside(joints: np.ndarray) -> bool:
    return bool(np.all(np.abs(joints[0, :2]) <= SPACE_HALF))


def make_sequence(sc: Scenario, fps: float, noise: NoiseModel,
                  rng: np.random.Generator) -> Sequence:
    """Ground truth and decoder-like detections of one scenario at `fps`."""
    frames = int(round(sc.seconds * fps))
    stamps = (1_000_000_000 + np.arange(frames) * (1e9 / fps)).astype(np.int64)
    gt = np.array([[w.joints(k / fps) for w in sc.walkers] for k in range(frames)])
    present = np.array([[_inside(gt[k, p]) for p in range(len(sc.walkers))] for k in range(frames)])
    sigma = np.full((NUM_JOINTS, 1), noise.sigma)
    sigma[list(EXTREMITIES)] = noise.sigma_extremity
    p_drop = np.full(NUM_JOINTS, noise.drop_joint)
    p_drop[list(EXTREMITIES)] = noise.drop_extremity
    dets: list[list[Skeleton3D]] = []
    for k in range(frames):
        frame = []
        for p in range(len(sc.walkers)):
            a, b = sc.hidden.get(p, (0, 0))
            if not present[k, p] or a <= k < b or rng.random() < noise.miss_person:
                continue
            joints = gt[k, p] + rng.normal(0.0, 1.0, (NUM_JOINTS, 3)) * sigma
            gross = rng.random(NUM_JOINTS) < noise.gross_error
            joints[gross] += _random_offsets(rng, int(gross.sum()), 0.15, 0.3)
            scores = rng.uniform(0.4, 0.95, NUM_JOINTS)
            drop = rng.random(NUM_JOINTS) < p_drop
            joints[drop], scores[drop] = np.nan, 0.0
            frame.append(Skeleton3D(joints=joints, joint_scores=scores,
                                    score=float(rng.uniform(0.5, 1))))
        for _ in range(rng.poisson(noise.false_positives)):
            frame.append(_ghost(rng, gt[k, rng.integers(len(sc.walkers))]))
        order = rng.permutation(len(frame))           # the decoder's order means nothing
        dets.append([frame[i] for i in order])
    necks = gt[:, :, 0, :2]
    seps = [np.linalg.norm(necks[k, i] - necks[k, j]) for k in range(frames)
            for i in range(len(sc.walkers)) for j in range(i + 1, len(sc.walkers))
            if present[k, i] and present[k, j]]
    return Sequence(sc.name, stamps, gt, present, dets, float(min(seps)) if seps else math.inf,
                    sc.note)


def _random_offsets(rng: np.random.Generator, n: int, lo: float, hi: float) -> np.ndarray:
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True) + 1e-12
    return d * rng.uniform(lo, hi, (n, 1))


def _ghost(rng: np.random.Generator, near: np.ndarray) -> Skeleton3D:
    """A false positive: a partial body (8-10 joints) somewhere in the space, low score."""
    joints = near - near[0] + np.array([*rng.uniform(-SPACE_HALF, SPACE_HALF, 2), near[0, 2]])
    joints = joints + rng.normal(0, 0.05, joints.shape)
    keep = rng.permutation(NUM_JOINTS)[: rng.integers(8, 11)]
    mask = np.zeros(NUM_JOINTS, dtype=bool)
    mask[keep] = True
    joints[~mask] = np.nan
    return Skeleton3D(joints=joints, joint_scores=np.where(mask, 0.35, 0.0),
                      score=float(rng.uniform(0.2, 0.5)))


# -- metrics ------------------------------------------------------------------------------------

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
    idsw_after_gap: int = 0          # switches after the GT person was unmatched > gap frames
    frag: int = 0
    idf1: float = 0.0
    motp: float = 0.0
    matches: list[dict[int, int]] = field(default_factory=list)   # per frame: gt -> hyp id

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
        for p in gts:                       # keep last frame's correspondence when still valid
            h = res.matches[-1].get(p) if res.matches else None
            if h is not None and h in by_id and d[(p, h)] < MATCH_THRESHOLD:
                match[p] = h
        rest_g = [p for p in gts if p not in match]
        rest_h = [h.id for h in hyps if h.id not in match.values()]
        if rest_g and rest_h:
            cost = np.array([[d[(p, h)] if d[(p, h)] < MATCH_THRESHOLD else 1e6 for h in rest_h]
                             for p in rest_g])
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
    jitter: float          # mean |x[t+1] - 2 x[t] + x[t-1]| of the output (metres / frame^2)
    jitter_err: float      # the same of (output - GT): the noise part of the jitter
    mpjpe: float           # mean joint error vs GT (metres)
    lag: float             # frames: shift of GT that best explains the output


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
    x = np.stack([x for _, _, x in pairs])                      # (N, 14, 3)
    best, best_err = math.nan, math.inf
    for lag in LAG_RANGE:
        t = k - lag
        ok = (t >= 0) & (t <= frames - 1)
        if not ok.any():
            continue
        i = np.minimum(t[ok].astype(np.int64), frames - 2)
        f = (t[ok] - i)[:, None, None]
        g = (1 - f) * seq.gt[i, person[ok]] + f * seq.gt[i + 1, person[ok]]
        e = np.linalg.norm(x[ok] - g, axis=-1)                   # (n, 14), NaN = missing
        err = float(np.nanmean(e)) if np.isfinite(e).any() else math.inf
        if err < best_err:
            best, best_err = float(lag), err
    return best


# -- running ------------------------------------------------------------------------------------

def track(seq: Sequence, cfg: TrackerConfig) -> list[list[Skeleton3D]]:
    tracker = Tracker(cfg)
    return [tracker.update(dets, int(stamp)) for dets, stamp in zip(seq.detections, seq.stamps_ns)]


@dataclass
class SequenceReport:
    seq: Sequence
    mot: MotResult
    raw: SmoothStats
    smooth: SmoothStats
    outputs: list[list[Skeleton3D]]
    raw_outputs: list[list[Skeleton3D]]


def evaluate(cfg: TrackerConfig, fps: float = 15.0, seed: int = 0,
             noise: NoiseModel | None = None,
             select: Callable[[Scenario], bool] | None = None) -> list[SequenceReport]:
    """Run every scenario (seeded) through the tracker with smoothing off and on."""
    noise = noise or NoiseModel()
    rng = np.random.default_rng(seed)
    gap = max(cfg.max_missed_frames, int(math.ceil(cfg.max_missed_seconds * fps)))
    reports = []
    for sc in scenarios():
        seq = make_sequence(sc, fps, noise, rng)     # drawn even when not selected: stable seeds
        if select is not None and not select(sc):
            continue
        raw_cfg = TrackerConfig(**{**cfg.__dict__, "smoothing": False})
        raw_out, out = track(seq, raw_cfg), track(seq, cfg)
        mot = clear_mot(seq, out, gap)
        raw_mot = clear_mot(seq, raw_out, gap)
        reports.append(SequenceReport(seq, mot, smooth_stats(seq, raw_out, raw_mot),
                                      smooth_stats(seq, out, mot), out, raw_out))
    return reports


def format_tables(reports: list[SequenceReport], fps: float) -> str:
    """The CLEAR-MOT table and the smoothing table, as printed by `eval --tracking`."""
    lines = [f"Tracking on synthetic sequences at {fps:g} fps "
             f"(match threshold {MATCH_THRESHOLD} m; IDSW/100 = id switches per 100 frames)", ""]
    head = (f"{'sequence':<14}{'frames':>7}{'GT':>6}{'min sep':>8}{'MOTA':>7}{'IDF1':>7}"
            f"{'MOTP cm':>8}{'FN':>5}{'FP':>5}{'IDSW':>5}{'reent':>6}{'IDSW/100':>9}{'FRAG':>5}")
    lines += [head, "-" * len(head)]
    tot = MotResult()
    for r in reports:
        m = r.mot
        lines.append(f"{r.seq.name:<14}{m.frames:>7}{m.gt:>6}{r.seq.min_separation:>7.2f}m"
                     f"{100 * m.mota:>6.1f}%{100 * m.idf1:>6.1f}%{100 * m.motp:>8.1f}{m.fn:>5}"
                     f"{m.fp:>5}{m.idsw:>5}{m.idsw_after_gap:>6}{100 * m.idsw / m.frames:>9.2f}"
                     f"{m.frag:>5}")
        for name in ("frames", "gt", "fn", "fp", "idsw", "idsw_after_gap", "frag"):
            setattr(tot, name, getattr(tot, name) + getattr(m, name))
    lines.append("-" * len(head))
    lines.append(f"{'all':<14}{tot.frames:>7}{tot.gt:>6}{'':>8}{100 * tot.mota:>6.1f}%{'':>7}"
                 f"{'':>8}{tot.fn:>5}{tot.fp:>5}{tot.idsw:>5}{tot.idsw_after_gap:>6}"
                 f"{100 * tot.idsw / max(tot.frames, 1):>9.2f}{tot.frag:>5}")
    far = [r for r in reports if r.seq.min_separation > MATCH_THRESHOLD]
    far_sw = sum(r.mot.idsw - r.mot.idsw_after_gap for r in far)
    lines.append(f"id switches where people stay > {MATCH_THRESHOLD} m apart (not counting "
                 f"re-entries after the track died): {far_sw} (goal 0)")
    lines.append("")
    head2 = (f"{'sequence':<14}{'jitter raw':>11}{'smoothed':>9}{'ratio':>7}{'GT':>7}"
             f"{'noise jit raw':>14}{'smoothed':>9}{'MPJPE raw':>10}{'smoothed':>9}"
             f"{'lag raw':>8}{'smoothed':>9}")
    lines += ["Smoothing (jitter = mean |x[t+1] - 2x[t] + x[t-1]| in mm; noise jitter = the same "
              "of output - GT; MPJPE in mm; lag in frames)", head2, "-" * len(head2)]
    for r in reports:
        a, b = r.raw, r.smooth
        lines.append(f"{r.seq.name:<14}{1000 * a.jitter:>11.1f}{1000 * b.jitter:>9.1f}"
                     f"{a.jitter / b.jitter:>7.2f}{1000 * _gt_jitter(r):>7.1f}"
                     f"{1000 * a.jitter_err:>14.1f}{1000 * b.jitter_err:>9.1f}"
                     f"{1000 * a.mpjpe:>10.1f}{1000 * b.mpjpe:>9.1f}{a.lag:>8.2f}{b.lag:>9.2f}")
    ja = np.mean([r.raw.jitter for r in reports])
    jb = np.mean([r.smooth.jitter for r in reports])
    lags = [r.smooth.lag for r in reports]
    lines.append(f"mean jitter ratio raw/smoothed: {ja / jb:.2f} (goal >= 2); "
                 f"max lag {max(lags):.2f} frames (goal <= 1)")
    lines += ["", "Error by joint group, all sequences (mm, raw -> smoothed): mean and 95th "
              "percentile"]
    raw, smooth = joint_errors(reports, "raw_outputs"), joint_errors(reports, "outputs")
    for name, joints in JOINT_GROUPS.items():
        ea, eb = raw[:, joints].ravel(), smooth[:, joints].ravel()
        ea, eb = ea[np.isfinite(ea)], eb[np.isfinite(eb)]
        lines.append(f"  {name:<18} mean {1000 * ea.mean():5.1f} -> {1000 * eb.mean():5.1f}   "
                     f"p95 {1000 * np.percentile(ea, 95):5.1f} -> "
                     f"{1000 * np.percentile(eb, 95):5.1f}")
    return "\n".join(lines)


JOINT_GROUPS: dict[str, list[int]] = {
    "neck, nose": [0, 1], "shoulders, hips": [2, 5, 8, 11], "elbows, knees": [3, 6, 9, 12],
    "wrists": [4, 7], "ankles": [10, 13]}


def joint_errors(reports: list[SequenceReport], which: str) -> np.ndarray:
    """(n, 14) joint errors (metres, NaN = missing) of every GT-matched output of `which`."""
    rows = []
    for r in reports:
        for k, hyps in enumerate(getattr(r, which)):
            by_id = {h.id: h for h in hyps}
            for p, h in r.mot.matches[k].items():
                if h in by_id:
                    rows.append(np.linalg.norm(by_id[h].joints - r.seq.gt[k, p], axis=1))
    return np.array(rows).reshape(-1, NUM_JOINTS)


def _gt_jitter(r: SequenceReport) -> float:
    gt = r.seq.gt
    acc = np.linalg.norm(gt[2:] - 2 * gt[1:-1] + gt[:-2], axis=-1)
    ok = r.seq.present[2:] & r.seq.present[1:-1] & r.seq.present[:-2]
    return float(acc[ok].mean())


# -- plot ---------------------------------------------------------------------------------------

PLOT_JOINTS = ((0, "neck"), (10, "r_ankle"))   # the best-smoothed joint and the worst (a foot)


def write_plot(reports: list[SequenceReport], path: Path) -> Path:
    """PNG per sequence: top view coloured by track id (GT paths grey), then the error of the
    neck and of the right ankle over time (plots.tracking_figure)."""
    from .plots import write_tracking_plot
    return write_tracking_plot(path, tracking_panels(reports), SPACE_HALF)


def tracking_panels(reports: list[SequenceReport], frames_shown: int = 60) -> list[TrackingPanel]:
    """What the tracking figure draws, per sequence: GT neck paths, output necks by track id,
    and the error traces of PLOT_JOINTS."""
    from .plots import TrackingPanel
    panels = []
    for rep in reports:
        necks: dict[int, list[np.ndarray]] = {}
        for hyps in rep.outputs:
            for h in hyps:
                if np.all(np.isfinite(h.joints[0])):
                    necks.setdefault(h.id, []).append(h.joints[0, :2])
        panels.append(TrackingPanel(
            f"{rep.seq.name}: IDSW {rep.mot.idsw}",
            rep.seq.gt[:, :, 0, :2].transpose(1, 0, 2),
            {i: np.array(xy) for i, xy in necks.items()},
            {label: error_trace(rep, joint, frames_shown) for joint, label in PLOT_JOINTS}))
    return panels


def error_trace(rep: SequenceReport, joint: int, frames_shown: int = 60) -> ErrorTrace | None:
    """Error (output - GT, metres, along the walking direction) of one joint of GT person 0
    over `frames_shown` frames from its first match, for the track matched first (frames where
    another track holds the person are NaN); None when it is matched in fewer than 3 frames."""
    from .plots import ErrorTrace
    matched = [k for k in range(rep.seq.gt.shape[0]) if 0 in rep.mot.matches[k]]
    if len(matched) < 3:
        return None
    start, first_id = matched[0], rep.mot.matches[matched[0]][0]
    frames = list(range(start, min(start + frames_shown, rep.seq.gt.shape[0])))
    heading = rep.seq.gt[frames[-1], 0, 0, :2] - rep.seq.gt[frames[0], 0, 0, :2]
    heading = heading / (np.linalg.norm(heading) + 1e-9)

    def series(outs: list[list[Skeleton3D]]) -> np.ndarray:
        vals = []
        for k in frames:
            got = [s for s in outs[k] if s.id == first_id and rep.mot.matches[k].get(0) == s.id]
            err = got[0].joints[joint, :2] - rep.seq.gt[k, 0, joint, :2] if got else None
            vals.append(float(err @ heading) if err is not None and np.all(np.isfinite(err))
                        else math.nan)
        return np.array(vals)

    return ErrorTrace(first_id, series(rep.raw_outputs), series(rep.outputs))


# -- command line -------------------------------------------------------------------------------

def add_tracking_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `light3dpose eval --tracking` (all prefixed, so they never clash)."""
    g = parser.add_argument_group("tracking (--tracking)")
    g.add_argument("--tracking-fps", type=float, default=15.0,
                   help="frame rate of the synthetic sequences (default 15)")
    g.add_argument("--tracking-seed", type=int, default=0, help="random seed (default 0)")
    g.add_argument("--tracking-plot", type=Path, default=Path("tracking_eval.png"),
                   help="PNG written with trajectories and a joint's raw/smoothed/GT curve")
    g.add_argument("--tracking-sweep", type=str, default="10,30",
                   help="other frame rates for a one-line-each smoothing summary ('' = none)")
    g.add_argument("--tracking-config", type=Path, default=None,
                   help="YAML config whose estimator.tracker section is used (default: defaults)")


def run_tracking_eval(args: argparse.Namespace) -> int:
    """Print the tracking tables, write the plot; 0 when the goals are met, 1 otherwise."""
    from ..config import load_config

    fps = float(getattr(args, "tracking_fps", 15.0))
    seed = int(getattr(args, "tracking_seed", 0))
    cfg_path = getattr(args, "tracking_config", None)
    cfg = load_config(cfg_path).estimator.tracker if cfg_path else TrackerConfig()
    reports = evaluate(cfg, fps=fps, seed=seed)
    print(format_tables(reports, fps))
    sweep = [float(v) for v in str(getattr(args, "tracking_sweep", "") or "").split(",") if v]
    if sweep:
        print(f"\nBy frame rate (all sequences): {'fps':>5}{'IDSW':>6}{'MOTA':>7}"
              f"{'jitter ratio':>14}{'MPJPE raw':>11}{'smoothed':>9}{'lag':>6}")
        for f in sorted({fps, *sweep}):
            print("                              " + summary_line(
                reports if f == fps else evaluate(cfg, fps=f, seed=seed), f))
    plot = getattr(args, "tracking_plot", Path("tracking_eval.png"))
    if plot:
        print(f"plot: {write_plot(reports, Path(plot))}")
    ok = goals_met(reports)
    print(f"goals at {fps:g} fps: {'met' if ok else 'NOT met'}")
    return 0 if ok else 1


def summary_line(reports: list[SequenceReport], fps: float) -> str:
    """fps, id switches, MOTA, jitter ratio, MPJPE raw/smoothed (mm), max lag (frames)."""
    gt = sum(r.mot.gt for r in reports)
    errors = sum(r.mot.fn + r.mot.fp + r.mot.idsw for r in reports)
    ratio = np.mean([r.raw.jitter for r in reports]) / np.mean([r.smooth.jitter for r in reports])
    return (f"{fps:>5g}{sum(r.mot.idsw for r in reports):>6}{100 * (1 - errors / gt):>6.1f}%"
            f"{ratio:>14.2f}{1000 * np.mean([r.raw.mpjpe for r in reports]):>11.1f}"
            f"{1000 * np.mean([r.smooth.mpjpe for r in reports]):>9.1f}"
            f"{max(r.smooth.lag for r in reports):>6.2f}")


def goals_met(reports: list[SequenceReport]) -> bool:
    far = [r for r in reports if r.seq.min_separation > MATCH_THRESHOLD]
    switches = sum(r.mot.idsw - r.mot.idsw_after_gap for r in far)
    ratio = np.mean([r.raw.jitter for r in reports]) / np.mean([r.smooth.jitter for r in reports])
    return bool(switches == 0 and ratio >= 2.0 and max(r.smooth.lag for r in reports) <= 1.0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m light3dpose_ros.eval.tracking",
                                     description=__doc__.splitlines()[0])
    add_tracking_arguments(parser)
    return run_tracking_eval(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
