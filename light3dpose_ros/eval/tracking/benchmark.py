"""The tracking benchmark's run: every scenario through the tracker, smoothing off and on.

The same detections go through the tracker twice, smoothing off ("raw") and on ("smoothed"), so
the association is identical and only the filter differs. Goals (docs/tracking.md): 0 id switches
where people stay > 0.5 m apart, jitter at least halved, <= 1 frame of lag.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ...config import TrackerConfig
from ...tracker import Tracker
from ...types import Skeleton3D
from .metrics import MotResult, SmoothStats, clear_mot, smooth_stats
from .scenes import SPACE_HALF, NoiseModel, Scenario, Sequence, make_sequence, scenarios

if TYPE_CHECKING:
    from ..plots import ErrorTrace, TrackingPanel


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


def evaluate(
    cfg: TrackerConfig,
    fps: float = 15.0,
    seed: int = 0,
    noise: NoiseModel | None = None,
    select: Callable[[Scenario], bool] | None = None,
) -> list[SequenceReport]:
    """Run every scenario (seeded) through the tracker with smoothing off and on."""
    noise = noise or NoiseModel()
    rng = np.random.default_rng(seed)
    gap = max(cfg.max_missed_frames, int(math.ceil(cfg.max_missed_seconds * fps)))
    reports = []
    for sc in scenarios():
        seq = make_sequence(sc, fps, noise, rng)  # drawn even when not selected: stable seeds
        if select is not None and not select(sc):
            continue
        raw_cfg = TrackerConfig(**{**cfg.__dict__, "smoothing": False})
        raw_out, out = track(seq, raw_cfg), track(seq, cfg)
        mot = clear_mot(seq, out, gap)
        raw_mot = clear_mot(seq, raw_out, gap)
        reports.append(
            SequenceReport(
                seq, mot, smooth_stats(seq, raw_out, raw_mot), smooth_stats(seq, out, mot), out, raw_out
            )
        )
    return reports


PLOT_JOINTS = ((0, "neck"), (10, "r_ankle"))  # the best-smoothed joint and the worst (a foot)


def write_plot(reports: list[SequenceReport], path: Path) -> Path:
    """PNG per sequence: top view coloured by track id (GT paths grey), then the error of the
    neck and of the right ankle over time (plots.tracking_figure)."""
    from ..plots import write_tracking_plot

    return write_tracking_plot(path, tracking_panels(reports), SPACE_HALF)


def tracking_panels(reports: list[SequenceReport], frames_shown: int = 60) -> list[TrackingPanel]:
    """What the tracking figure draws, per sequence: GT neck paths, output necks by track id,
    and the error traces of PLOT_JOINTS."""
    from ..plots import TrackingPanel

    panels = []
    for rep in reports:
        necks: dict[int, list[np.ndarray]] = {}
        for hyps in rep.outputs:
            for h in hyps:
                if np.all(np.isfinite(h.joints[0])):
                    necks.setdefault(h.id, []).append(h.joints[0, :2])
        panels.append(
            TrackingPanel(
                f"{rep.seq.name}: IDSW {rep.mot.idsw}",
                rep.seq.gt[:, :, 0, :2].transpose(1, 0, 2),
                {i: np.array(xy) for i, xy in necks.items()},
                {label: error_trace(rep, joint, frames_shown) for joint, label in PLOT_JOINTS},
            )
        )
    return panels


def error_trace(rep: SequenceReport, joint: int, frames_shown: int = 60) -> ErrorTrace | None:
    """Error (output - GT, metres, along the walking direction) of one joint of GT person 0
    over `frames_shown` frames from its first match, for the track matched first (frames where
    another track holds the person are NaN); None when it is matched in fewer than 3 frames."""
    from ..plots import ErrorTrace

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
            vals.append(float(err @ heading) if err is not None and np.all(np.isfinite(err)) else math.nan)
        return np.array(vals)

    return ErrorTrace(first_id, series(rep.raw_outputs), series(rep.outputs))
