"""The tracking benchmark's printed tables, its one-line summary and its goals."""

from __future__ import annotations

import numpy as np

from ...layout import NUM_JOINTS
from .benchmark import SequenceReport
from .metrics import MATCH_THRESHOLD, MotResult


def format_tables(reports: list[SequenceReport], fps: float) -> str:
    """The CLEAR-MOT table and the smoothing table, as printed by `eval --tracking`."""
    lines = [
        f"Tracking on synthetic sequences at {fps:g} fps "
        f"(match threshold {MATCH_THRESHOLD} m; IDSW/100 = id switches per 100 frames)",
        "",
    ]
    head = (
        f"{'sequence':<14}{'frames':>7}{'GT':>6}{'min sep':>8}{'MOTA':>7}{'IDF1':>7}"
        f"{'MOTP cm':>8}{'FN':>5}{'FP':>5}{'IDSW':>5}{'reent':>6}{'IDSW/100':>9}{'FRAG':>5}"
    )
    lines += [head, "-" * len(head)]
    tot = MotResult()
    for r in reports:
        m = r.mot
        lines.append(
            f"{r.seq.name:<14}{m.frames:>7}{m.gt:>6}{r.seq.min_separation:>7.2f}m"
            f"{100 * m.mota:>6.1f}%{100 * m.idf1:>6.1f}%{100 * m.motp:>8.1f}{m.fn:>5}"
            f"{m.fp:>5}{m.idsw:>5}{m.idsw_after_gap:>6}{100 * m.idsw / m.frames:>9.2f}"
            f"{m.frag:>5}"
        )
        for name in ("frames", "gt", "fn", "fp", "idsw", "idsw_after_gap", "frag"):
            setattr(tot, name, getattr(tot, name) + getattr(m, name))
    lines.append("-" * len(head))
    lines.append(
        f"{'all':<14}{tot.frames:>7}{tot.gt:>6}{'':>8}{100 * tot.mota:>6.1f}%{'':>7}"
        f"{'':>8}{tot.fn:>5}{tot.fp:>5}{tot.idsw:>5}{tot.idsw_after_gap:>6}"
        f"{100 * tot.idsw / max(tot.frames, 1):>9.2f}{tot.frag:>5}"
    )
    far = [r for r in reports if r.seq.min_separation > MATCH_THRESHOLD]
    far_sw = sum(r.mot.idsw - r.mot.idsw_after_gap for r in far)
    lines.append(
        f"id switches where people stay > {MATCH_THRESHOLD} m apart (not counting "
        f"re-entries after the track died): {far_sw} (goal 0)"
    )
    lines.append("")
    head2 = (
        f"{'sequence':<14}{'jitter raw':>11}{'smoothed':>9}{'ratio':>7}{'GT':>7}"
        f"{'noise jit raw':>14}{'smoothed':>9}{'MPJPE raw':>10}{'smoothed':>9}"
        f"{'lag raw':>8}{'smoothed':>9}"
    )
    lines += [
        "Smoothing (jitter = mean |x[t+1] - 2x[t] + x[t-1]| in mm; noise jitter = the same "
        "of output - GT; MPJPE in mm; lag in frames)",
        head2,
        "-" * len(head2),
    ]
    for r in reports:
        a, b = r.raw, r.smooth
        lines.append(
            f"{r.seq.name:<14}{1000 * a.jitter:>11.1f}{1000 * b.jitter:>9.1f}"
            f"{a.jitter / b.jitter:>7.2f}{1000 * _gt_jitter(r):>7.1f}"
            f"{1000 * a.jitter_err:>14.1f}{1000 * b.jitter_err:>9.1f}"
            f"{1000 * a.mpjpe:>10.1f}{1000 * b.mpjpe:>9.1f}{a.lag:>8.2f}{b.lag:>9.2f}"
        )
    ja = np.mean([r.raw.jitter for r in reports])
    jb = np.mean([r.smooth.jitter for r in reports])
    lags = [r.smooth.lag for r in reports]
    lines.append(
        f"mean jitter ratio raw/smoothed: {ja / jb:.2f} (goal >= 2); "
        f"max lag {max(lags):.2f} frames (goal <= 1)"
    )
    lines += ["", "Error by joint group, all sequences (mm, raw -> smoothed): mean and 95th percentile"]
    raw, smooth = joint_errors(reports, "raw_outputs"), joint_errors(reports, "outputs")
    for name, joints in JOINT_GROUPS.items():
        ea, eb = raw[:, joints].ravel(), smooth[:, joints].ravel()
        ea, eb = ea[np.isfinite(ea)], eb[np.isfinite(eb)]
        lines.append(
            f"  {name:<18} mean {1000 * ea.mean():5.1f} -> {1000 * eb.mean():5.1f}   "
            f"p95 {1000 * np.percentile(ea, 95):5.1f} -> "
            f"{1000 * np.percentile(eb, 95):5.1f}"
        )
    return "\n".join(lines)


JOINT_GROUPS: dict[str, list[int]] = {
    "neck, nose": [0, 1],
    "shoulders, hips": [2, 5, 8, 11],
    "elbows, knees": [3, 6, 9, 12],
    "wrists": [4, 7],
    "ankles": [10, 13],
}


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


def summary_line(reports: list[SequenceReport], fps: float) -> str:
    """fps, id switches, MOTA, jitter ratio, MPJPE raw/smoothed (mm), max lag (frames)."""
    gt = sum(r.mot.gt for r in reports)
    errors = sum(r.mot.fn + r.mot.fp + r.mot.idsw for r in reports)
    ratio = np.mean([r.raw.jitter for r in reports]) / np.mean([r.smooth.jitter for r in reports])
    return (
        f"{fps:>5g}{sum(r.mot.idsw for r in reports):>6}{100 * (1 - errors / gt):>6.1f}%"
        f"{ratio:>14.2f}{1000 * np.mean([r.raw.mpjpe for r in reports]):>11.1f}"
        f"{1000 * np.mean([r.smooth.mpjpe for r in reports]):>9.1f}"
        f"{max(r.smooth.lag for r in reports):>6.2f}"
    )


def goals_met(reports: list[SequenceReport]) -> bool:
    far = [r for r in reports if r.seq.min_separation > MATCH_THRESHOLD]
    switches = sum(r.mot.idsw - r.mot.idsw_after_gap for r in far)
    ratio = np.mean([r.raw.jitter for r in reports]) / np.mean([r.smooth.jitter for r in reports])
    return bool(switches == 0 and ratio >= 2.0 and max(r.smooth.lag for r in reports) <= 1.0)
