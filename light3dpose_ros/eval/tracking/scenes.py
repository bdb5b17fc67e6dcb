"""The tracking benchmark's sequences: ground-truth walking people and decoder-like detections.

Each sequence is walking people (synth/walkers.py: legs, arms, bobbing, on straight or curved
paths) turned into what the decoder outputs: per-joint noise (more at wrists and ankles), missing
joints, rare gross joint errors, missed detections and false-positive partial skeletons.

Scenarios: `walk` (3 people, always > 0.5 m apart), `cross` (paths crossing, people > 0.5 m
apart), `pass_close` (two people passing 0.3 m apart), `leave_reenter` (one person walks out of
the space and comes back: a new id is expected), `occlusion` (one person undetected for 4 frames).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...layout import NUM_JOINTS
from ...synth.walkers import Walker
from ...types import Skeleton3D

SPACE_HALF = 3.0  # metres: people with |x| or |y| beyond this are outside the space
EXTREMITIES = (4, 7, 10, 13)  # wrists and ankles: noisier and missed more often


# Detector-like noise (metres, probabilities per joint / per person-frame / per frame).
@dataclass
class NoiseModel:
    sigma: float = 0.02  # per-axis joint noise
    sigma_extremity: float = 0.03  # wrists and ankles
    drop_joint: float = 0.02
    drop_extremity: float = 0.08
    gross_error: float = 0.01  # a joint displaced by 0.15-0.3 m
    miss_person: float = 0.03
    false_positives: float = 0.05  # expected ghosts per frame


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
        Scenario(
            "walk",
            [
                Walker([(-2.5, -1.5), (2.5, -1.5)], 1.3, 1.80),
                Walker([(2.5, 0.2), (-2.5, 0.2)], 1.1, 1.65, phase0=1.0),
                Walker([(-2, 1.8), (0, 2.4), (2, 1.8), (0, 1.2), (-2, 1.8)], 1.0, 1.70, phase0=2.0),
            ],
            9.0,
            note="3 people, > 0.5 m apart",
        ),
        Scenario(
            "cross",
            [
                Walker([(-2.5, 0.0), (2.5, 0.0)], 1.3, 1.75),
                Walker([(0.0, -2.5), (0.0, 2.5)], 1.2, 1.60, start=1.2, phase0=0.5),
                Walker([(2.0, 2.0), (-2.0, -2.0)], 1.0, 1.85, start=3.0, phase0=2.5),
            ],
            9.0,
            note="paths cross, people > 0.5 m apart",
        ),
        Scenario(
            "pass_close",
            [
                Walker([(-2.5, 0.15), (2.5, 0.15)], 1.3, 1.75),
                Walker([(2.5, -0.15), (-2.5, -0.15)], 1.3, 1.70, phase0=1.5),
            ],
            5.0,
            note="two people pass 0.3 m apart",
        ),
        Scenario(
            "leave_reenter",
            [
                Walker([(0.0, -1.0), (4.2, -1.0), (4.2, 1.0), (0.0, 1.0)], 1.3, 1.75),
                Walker([(-2.0, -2.0), (-2.0, 2.0)], 0.8, 1.65, phase0=1.0),
            ],
            9.0,
            note="one leaves the space for ~2.5 s (new id expected)",
        ),
        Scenario(
            "occlusion",
            [
                Walker([(-2.5, -0.8), (2.5, -0.8)], 1.2, 1.75),
                Walker([(2.5, 0.8), (-2.5, 0.8)], 1.0, 1.65, phase0=1.0),
            ],
            6.0,
            hidden={0: (30, 34)},
            note="one undetected for 4 frames",
        ),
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


def make_sequence(sc: Scenario, fps: float, noise: NoiseModel, rng: np.random.Generator) -> Sequence:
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
            frame.append(Skeleton3D(joints=joints, joint_scores=scores, score=float(rng.uniform(0.5, 1))))
        for _ in range(rng.poisson(noise.false_positives)):
            frame.append(_ghost(rng, gt[k, rng.integers(len(sc.walkers))]))
        order = rng.permutation(len(frame))  # the decoder's order means nothing
        dets.append([frame[i] for i in order])
    necks = gt[:, :, 0, :2]
    seps = [
        np.linalg.norm(necks[k, i] - necks[k, j])
        for k in range(frames)
        for i in range(len(sc.walkers))
        for j in range(i + 1, len(sc.walkers))
        if present[k, i] and present[k, j]
    ]
    return Sequence(sc.name, stamps, gt, present, dets, float(min(seps)) if seps else math.inf, sc.note)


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
    return Skeleton3D(
        joints=joints, joint_scores=np.where(mask, 0.35, 0.0), score=float(rng.uniform(0.2, 0.5))
    )
