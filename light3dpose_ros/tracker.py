"""3D multi-person tracking: stable ids and per-joint smoothing, driven by stamps only.

`Tracker.update(skeletons, stamp_ns)` takes one frame of anonymous decoder output and returns the
confirmed tracks seen in that frame, with `id` set and smoothed joints. Everything depends on the
stamps (never the wall clock), so replaying a recording gives exactly the ids of the live run.

- Association: Hungarian assignment (`scipy.optimize.linear_sum_assignment`) on the mean 3D
  distance over joints present in both the detection and the track's constant-velocity
  prediction; pairs farther than `gate` metres are never matched. Confirmed tracks are matched
  first, then tentative ones, so a false positive cannot steal a detection from a known person.
- Birth: a tentative track is confirmed (and only then given an id) after `birth_frames`
  consecutive matched frames. Ids are never reused within a run.
- Death: after `max_missed_frames` frames without a match or `max_missed_seconds` of stamp time.
- Smoothing: a One Euro filter per joint (Casiez et al., CHI 2012), optionally with a
  constant-velocity prediction step (`predict`) that removes its lag on steady motion. A joint
  missing from a detection is filled from its filter for at most `joint_hold_frames` frames; a
  joint not seen for longer is reported missing (NaN): the tracker never invents joints.
  Likewise a confirmed track the detector misses is still reported (predicted, `extra["coasted"]`)
  for `coast_frames` frames, with only the joints still within `joint_hold_frames`.
- A stamp earlier than the previous one (a looping bag, a restarted player) drops all tracks with a
  warning; ids keep counting. `reset()` starts a new run (ids from 0 again).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from .config import TrackerConfig
from .layout import NUM_JOINTS
from .types import Skeleton3D

LOG = logging.getLogger(__name__)

MAX_SPEED = 6.0  # m/s: track velocity estimates are clamped to this (a sprinting person)
VELOCITY_GAIN = 0.5  # weight of a new velocity measurement against the running estimate
OUTLIER_FACTOR = 2.0  # a joint farther than gate * this from its prediction restarts its filter
_NO_MATCH = 1e6  # cost of a forbidden pair in the assignment matrix


def _alpha(cutoff_hz: np.ndarray | float, dt: np.ndarray | float) -> np.ndarray:
    """Smoothing factor of a first-order low-pass with the given cut-off for a step of dt s."""
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff_hz, dtype=np.float64))
    return 1.0 / (1.0 + tau / np.asarray(dt, dtype=np.float64))


class JointFilter:
    """One Euro filters for the 14 joints of one track; each joint keeps its own last stamp."""

    def __init__(self, cfg: TrackerConfig) -> None:
        self.cfg = cfg
        self.value = np.full((NUM_JOINTS, 3), np.nan)  # filtered position
        self.deriv = np.zeros((NUM_JOINTS, 3))  # filtered velocity (m/s)
        self.stamp = np.zeros(NUM_JOINTS, dtype=np.int64)
        self.active = np.zeros(NUM_JOINTS, dtype=bool)
        self.samples = np.zeros(NUM_JOINTS, dtype=np.int64)  # observations since (re)start

    def restart(self, mask: np.ndarray) -> None:
        """Forget the joints in `mask` (the next observation starts them afresh)."""
        self.active &= ~mask
        self.samples[mask] = 0
        self.value[mask] = np.nan
        self.deriv[mask] = 0.0

    def update(
        self, x: np.ndarray, mask: np.ndarray, stamp_ns: int, body_velocity: np.ndarray | None = None
    ) -> None:
        """Filter the (14, 3) observation `x` at the joints in `mask`.

        With `predict` this is One Euro in a frame moving with `body_velocity` (the track's):
        each joint is first moved on by the body's constant velocity, so walking adds no lag, and
        the cut-off follows the joint's speed relative to the body (a swinging arm or leg).
        """
        fresh = mask & ~self.active
        self.value[fresh] = x[fresh]
        self.deriv[fresh] = 0.0
        run = mask & self.active
        if run.any():
            dt = np.maximum((stamp_ns - self.stamp[run]) * 1e-9, 1e-6)[:, None]  # (n, 1)
            prev, dprev = self.value[run], self.deriv[run]
            body = _body(body_velocity) if self.cfg.predict else np.zeros(3)
            pred = prev + body * dt
            rate = (x[run] - prev) / dt
            # the second sample gives the first velocity: take it whole (One Euro starts from 0,
            # which makes the prediction lag a person who is already walking when first seen)
            a_d = np.where(self.samples[run, None] == 1, 1.0, _alpha(self.cfg.d_cutoff, dt))
            deriv = dprev + a_d * (rate - dprev)
            rel = deriv - body
            cutoff = self.cfg.min_cutoff + self.cfg.beta * np.linalg.norm(rel, axis=1, keepdims=True)
            self.value[run] = pred + _alpha(cutoff, dt) * (x[run] - pred)
            self.deriv[run] = deriv
        self.stamp[mask] = stamp_ns
        self.active |= mask
        self.samples[mask] += 1

    def predict(self, stamp_ns: int, mask: np.ndarray, body_velocity: np.ndarray | None = None) -> np.ndarray:
        """(14, 3) positions at `stamp_ns` for the joints in `mask` (NaN elsewhere), moved on by
        the body's velocity (the joints' own velocities are too noisy to extrapolate)."""
        out = np.full((NUM_JOINTS, 3), np.nan)
        sel = mask & self.active
        dt = ((stamp_ns - self.stamp[sel]) * 1e-9)[:, None]
        out[sel] = self.value[sel] + _body(body_velocity) * dt
        return out


def _body(velocity: np.ndarray | None) -> np.ndarray:
    return np.zeros(3) if velocity is None else np.asarray(velocity, dtype=np.float64)


@dataclass
class _Track:
    """One tracked person (tentative until confirmed, then it has an id)."""

    key: int  # creation order (deterministic tie-breaks)
    ref: np.ndarray  # (14, 3) last observed raw position per joint
    ref_stamp: np.ndarray  # (14,) stamp of that observation (ns)
    ref_score: np.ndarray  # (14,) its joint score
    filt: JointFilter
    last_stamp: int
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    id: int = -1
    hits: int = 1
    score: float = 0.0  # last matched detection's score
    layout: str = "cmu14"
    missed: int = 0  # consecutive frames without a match
    joint_missed: np.ndarray = field(default_factory=lambda: np.zeros(NUM_JOINTS, dtype=np.int64))

    @property
    def confirmed(self) -> bool:
        return self.id >= 0

    def predicted(self, stamp_ns: int) -> np.ndarray:
        """Constant-velocity prediction of every joint ever seen, at `stamp_ns`."""
        dt = (stamp_ns - self.ref_stamp) * 1e-9
        return self.ref + self.velocity[None, :] * dt[:, None]


def _distances(preds: np.ndarray, dets: np.ndarray) -> np.ndarray:
    """(T, D) mean joint distance over joints present in both (inf when they share none)."""
    d = np.linalg.norm(preds[:, None] - dets[None], axis=-1)  # (T, D, 14), NaN = missing
    both = np.isfinite(d)
    count = both.sum(axis=-1)
    total = np.where(both, d, 0.0).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), math.inf)


class Tracker:
    """Stable ids + One Euro smoothing for per-frame 3D skeletons (see the module docstring)."""

    def __init__(self, cfg: TrackerConfig | None = None) -> None:
        self.cfg = cfg or TrackerConfig()
        if self.cfg.gate <= 0:
            raise ValueError(f"tracker.gate: expected > 0 metres, got {self.cfg.gate}")
        if self.cfg.birth_frames < 1:
            raise ValueError(f"tracker.birth_frames: expected >= 1, got {self.cfg.birth_frames}")
        self.reset()

    def reset(self) -> None:
        """Start a new run: no tracks, ids from 0 again."""
        self._tracks: list[_Track] = []
        self._next_id = 0
        self._next_key = 0
        self._last_stamp: int | None = None
        self._last_output: list[Skeleton3D] = []
        self.stamp_resets = 0  # how many backward stamp jumps dropped the tracks

    @property
    def num_tracks(self) -> int:
        """Live tracks, tentative ones included."""
        return len(self._tracks)

    def update(self, skeletons: list[Skeleton3D], stamp_ns: int) -> list[Skeleton3D]:
        """Associate one frame's skeletons; return the confirmed tracks matched in it (id set)."""
        stamp_ns = int(stamp_ns)
        if self._last_stamp is not None and stamp_ns <= self._last_stamp:
            if stamp_ns == self._last_stamp:
                LOG.warning("tracker: stamp %d repeated; returning the previous output", stamp_ns)
                return [_copy(s) for s in self._last_output]
            LOG.warning(
                "tracker: stamp went back by %.3f s (looping bag?); dropping %d tracks",
                (self._last_stamp - stamp_ns) * 1e-9,
                len(self._tracks),
            )
            self._tracks = []
            self.stamp_resets += 1
        self._last_stamp = stamp_ns
        dets = [s for s in skeletons if s.valid.any()]
        self._expire(stamp_ns)
        matched: dict[int, int] = {}  # track index -> detection index
        free = list(range(len(dets)))
        for confirmed in (True, False):
            idx = [i for i, t in enumerate(self._tracks) if t.confirmed == confirmed]
            pairs = self._associate([self._tracks[i] for i in idx], [dets[d] for d in free], stamp_ns)
            for ti, di in pairs:
                matched[idx[ti]] = free[di]
            used = {free[di] for _, di in pairs}
            free = [d for d in free if d not in used]
        out: list[Skeleton3D] = []
        survivors: list[_Track] = []
        for i, track in enumerate(self._tracks):
            if i in matched:
                result = self._apply(track, dets[matched[i]], stamp_ns)
                if result is not None:
                    out.append(result)
                survivors.append(track)
            elif track.confirmed:
                track.missed += 1
                track.joint_missed += 1
                if track.missed <= self.cfg.max_missed_frames:
                    survivors.append(track)
                    if track.missed <= self.cfg.coast_frames:
                        coasted = self._coast(track, stamp_ns)
                        if coasted is not None:
                            out.append(coasted)
            # a tentative track that misses a frame is dropped: births need consecutive frames
        for d in free:
            survivors.append(self._new_track(dets[d], stamp_ns))
            if self.cfg.birth_frames <= 1:
                out.append(self._confirm_and_emit(survivors[-1], dets[d]))
        self._tracks = survivors
        out.sort(key=lambda s: s.id)
        self._last_output = out
        return [_copy(s) for s in out]

    # -- internals -------------------------------------------------------------------------

    def _expire(self, stamp_ns: int) -> None:
        limit = self.cfg.max_missed_seconds * 1e9
        self._tracks = [t for t in self._tracks if stamp_ns - t.last_stamp <= limit]

    def _associate(
        self, tracks: list[_Track], dets: list[Skeleton3D], stamp_ns: int
    ) -> list[tuple[int, int]]:
        if not tracks or not dets:
            return []
        dist = _distances(
            np.stack([t.predicted(stamp_ns) for t in tracks]), np.stack([d.joints for d in dets])
        )
        cost = np.where(dist <= self.cfg.gate, dist, _NO_MATCH)
        rows, cols = linear_sum_assignment(cost)
        return [(int(r), int(c)) for r, c in zip(rows, cols) if cost[r, c] < _NO_MATCH]

    def _new_track(self, det: Skeleton3D, stamp_ns: int) -> _Track:
        valid = det.valid
        track = _Track(
            key=self._next_key,
            ref=np.where(valid[:, None], det.joints, np.nan),
            ref_stamp=np.full(NUM_JOINTS, stamp_ns, dtype=np.int64),
            ref_score=np.where(valid, det.joint_scores, 0.0),
            filt=JointFilter(self.cfg),
            last_stamp=stamp_ns,
            score=float(det.score),
            layout=det.layout,
        )
        self._next_key += 1
        track.filt.update(det.joints, valid, stamp_ns)
        track.joint_missed[~valid] = self.cfg.joint_hold_frames + 1
        return track

    def _update_velocity(self, track: _Track, det: Skeleton3D, stamp_ns: int) -> None:
        both = det.valid & np.all(np.isfinite(track.ref), axis=1)
        dt = (stamp_ns - track.ref_stamp[both]) * 1e-9
        if not both.any() or np.any(dt <= 0):
            return
        rate = ((det.joints[both] - track.ref[both]) / dt[:, None]).mean(axis=0)
        gain = 1.0 if track.hits == 1 else VELOCITY_GAIN
        v = track.velocity + gain * (rate - track.velocity)
        speed = float(np.linalg.norm(v))
        track.velocity = v if speed <= MAX_SPEED else v * (MAX_SPEED / speed)

    def _apply(self, track: _Track, det: Skeleton3D, stamp_ns: int) -> Skeleton3D | None:
        """Fold a matched detection into its track; the track's output if confirmed."""
        valid = det.valid
        track.filt.restart(track.joint_missed > self.cfg.joint_hold_frames)  # long gone: anew
        # A joint far from where the track expects it (a left/right swap, a wrong limb) restarts
        # its filter instead of dragging the smoothed value across.
        pred = track.filt.predict(stamp_ns, valid, track.velocity)
        jump = valid & np.all(np.isfinite(pred), axis=1)
        jump[jump] = np.linalg.norm(det.joints[jump] - pred[jump], axis=1) > self.cfg.gate * OUTLIER_FACTOR
        track.filt.restart(jump)
        self._update_velocity(track, det, stamp_ns)
        track.filt.update(det.joints, valid, stamp_ns, track.velocity)
        track.ref[valid] = det.joints[valid]
        track.ref_stamp[valid] = stamp_ns
        track.ref_score[valid] = det.joint_scores[valid]
        track.joint_missed[valid] = 0
        track.joint_missed[~valid] += 1
        stale = track.joint_missed > self.cfg.joint_hold_frames
        track.filt.restart(stale & track.filt.active)
        track.hits += 1
        track.missed = 0
        track.score, track.layout = float(det.score), det.layout
        track.last_stamp = stamp_ns
        if not track.confirmed:
            if track.hits < self.cfg.birth_frames:
                return None
            return self._confirm_and_emit(track, det)
        return self._emit(track, det, stamp_ns)

    def _coast(self, track: _Track, stamp_ns: int) -> Skeleton3D | None:
        """A confirmed track the detector missed this frame, predicted from its filters."""
        if not self.cfg.smoothing:
            return None
        keep = track.filt.active & (track.joint_missed <= self.cfg.joint_hold_frames)
        if not keep.any():
            return None
        decay = 1.0 - track.joint_missed / (self.cfg.joint_hold_frames + 1.0)
        scores = np.where(keep, track.ref_score * decay, 0.0)
        extra = {
            "track_hits": track.hits,
            "coasted": True,
            "filled_joints": [int(j) for j in np.flatnonzero(keep)],
        }
        return Skeleton3D(
            joints=track.filt.predict(stamp_ns, keep, track.velocity),
            joint_scores=scores,
            score=track.score * (1.0 - track.missed / (self.cfg.coast_frames + 1.0)),
            id=track.id,
            layout=track.layout,
            extra=extra,
        )

    def _confirm_and_emit(self, track: _Track, det: Skeleton3D) -> Skeleton3D:
        track.id = self._next_id
        self._next_id += 1
        return self._emit(track, det, track.last_stamp)

    def _emit(self, track: _Track, det: Skeleton3D, stamp_ns: int) -> Skeleton3D:
        valid = det.valid
        if not self.cfg.smoothing:
            joints, scores = det.joints.copy(), det.joint_scores.copy()
            filled = np.zeros_like(valid)
        else:
            filled = ~valid & track.filt.active & (track.joint_missed <= self.cfg.joint_hold_frames)
            joints = track.filt.predict(stamp_ns, valid | filled, track.velocity)
            joints[valid] = track.filt.value[valid]
            scores = np.where(valid, det.joint_scores, 0.0)
            decay = 1.0 - track.joint_missed / (self.cfg.joint_hold_frames + 1.0)
            scores[filled] = track.ref_score[filled] * decay[filled]
        extra = dict(det.extra)
        extra["track_hits"] = track.hits
        extra["filled_joints"] = [int(j) for j in np.flatnonzero(filled)]
        return Skeleton3D(
            joints=joints, joint_scores=scores, score=det.score, id=track.id, layout=det.layout, extra=extra
        )


def _copy(s: Skeleton3D) -> Skeleton3D:
    return Skeleton3D(
        joints=s.joints.copy(),
        joint_scores=s.joint_scores.copy(),
        score=s.score,
        id=s.id,
        layout=s.layout,
        extra=dict(s.extra),
    )
