"""Procedural 3D human poses in CMU14 order, and scenes of several people without interpenetration.

A small kinematic model: segment lengths are fractions of the body height (1.5-2.0 m, after
Drillis & Contini's anthropometric table, with per-person variation), joint angles are drawn per
action (standing, walking, reaching, sitting, crouching, bending, plus a wide "free" mix) inside
anatomical limits, and the body is put on the floor (z = 0) at a random place and heading.
World frame: metres, z up. Everything is numpy and seeded by the caller's `numpy.random.Generator`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from ..layout import CMU14_LIMBS, NUM_JOINTS

ACTIONS: Final[tuple[str, ...]] = (
    "standing",
    "walking",
    "reaching",
    "sitting",
    "crouching",
    "bending",
    "free",
)
ACTION_WEIGHTS: Final[tuple[float, ...]] = (0.18, 0.2, 0.17, 0.12, 0.1, 0.1, 0.13)

# Segment lengths as fractions of body height.
_TORSO, _SHOULDER_HALF, _HIP_HALF = 0.295, 0.115, 0.057
_UPPER_ARM, _FOREARM, _THIGH, _SHANK, _ANKLE_H = 0.172, 0.150, 0.245, 0.245, 0.039
_HEAD_UP, _HEAD_FWD = 0.095, 0.05

# (joint, lowest height above the floor in metres) used to put a body on the floor.
_FLOOR_CLEARANCE: Final[dict[int, float]] = {10: 0.07, 13: 0.07, 9: 0.06, 12: 0.06, 4: 0.04, 7: 0.04}


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@dataclass
class _Angles:
    """Joint angles in degrees; per side arrays are (right, left)."""

    bend: float = 0.0  # torso forward pitch
    lean: float = 0.0  # torso sideways roll
    twist: float = 0.0  # upper body yaw relative to the pelvis
    head_pitch: float = 0.0
    head_yaw: float = 0.0
    sh_flex: tuple[float, float] = (0.0, 0.0)  # arm raised forward (-40 .. 180)
    sh_abd: tuple[float, float] = (5.0, 5.0)  # arm raised sideways (0 .. 160)
    sh_rot: tuple[float, float] = (0.0, 0.0)  # humeral rotation (-70 .. 70)
    elbow: tuple[float, float] = (10.0, 10.0)  # elbow flexion (0 .. 150)
    hip_flex: tuple[float, float] = (0.0, 0.0)  # thigh forward (-30 .. 130)
    hip_abd: tuple[float, float] = (3.0, 3.0)  # thigh sideways (-10 .. 45)
    hip_rot: tuple[float, float] = (0.0, 0.0)  # (-25 .. 25)
    knee: tuple[float, float] = (3.0, 3.0)  # knee flexion (0 .. 150)


def _pair(rng: np.random.Generator, lo: float, hi: float) -> tuple[float, float]:
    return float(rng.uniform(lo, hi)), float(rng.uniform(lo, hi))


def _sample_angles(rng: np.random.Generator, action: str) -> _Angles:
    u = rng.uniform
    a = _Angles(
        bend=u(-5, 10),
        lean=u(-5, 5),
        twist=u(-15, 15),
        head_pitch=u(-20, 25),
        head_yaw=u(-40, 40),
        sh_flex=_pair(rng, -20, 30),
        sh_abd=_pair(rng, 0, 25),
        sh_rot=_pair(rng, -40, 40),
        elbow=_pair(rng, 0, 50),
        hip_flex=_pair(rng, -5, 12),
        hip_abd=_pair(rng, -3, 12),
        hip_rot=_pair(rng, -15, 15),
        knee=_pair(rng, 0, 15),
    )
    if action == "walking":
        swing = u(10, 35)
        side = 1.0 if rng.random() < 0.5 else -1.0
        a.hip_flex = (side * swing, -side * swing * u(0.4, 1.0))
        a.knee = (u(0, 20) if side > 0 else u(15, 60), u(15, 60) if side > 0 else u(0, 20))
        a.sh_flex = (-side * u(5, 35), side * u(5, 35))
        a.elbow = _pair(rng, 10, 60)
    elif action == "reaching":
        for k in range(2):
            if k == 0 or rng.random() < 0.5:
                i = int(rng.integers(2))
                flex, abd, elb = list(a.sh_flex), list(a.sh_abd), list(a.elbow)
                flex[i], abd[i], elb[i] = u(40, 180), u(0, 110), u(0, 70)
                a.sh_flex, a.sh_abd, a.elbow = tuple(flex), tuple(abd), tuple(elb)  # type: ignore
        a.bend = u(-10, 30)
        a.twist = u(-35, 35)
    elif action == "sitting":
        a.hip_flex = _pair(rng, 70, 105)
        a.knee = _pair(rng, 60, 115)
        a.hip_abd = _pair(rng, 0, 25)
        a.bend = u(-15, 25)
        a.sh_flex = _pair(rng, -10, 70)
        a.elbow = _pair(rng, 20, 110)
    elif action == "crouching":
        a.hip_flex = _pair(rng, 85, 130)
        a.knee = _pair(rng, 100, 150)
        a.hip_abd = _pair(rng, 5, 35)
        a.bend = u(15, 50)
        a.sh_flex = _pair(rng, 0, 90)
        a.elbow = _pair(rng, 10, 120)
        if rng.random() < 0.3:  # one knee on the ground
            i = int(rng.integers(2))
            hf, kn = list(a.hip_flex), list(a.knee)
            hf[i], kn[i] = u(-10, 20), u(80, 120)
            a.hip_flex, a.knee = tuple(hf), tuple(kn)  # type: ignore
    elif action == "bending":
        a.bend = u(40, 100)
        a.hip_flex = _pair(rng, -5, 20)
        a.knee = _pair(rng, 0, 35)
        a.sh_flex = tuple(a.bend + x for x in _pair(rng, -30, 30))  # type: ignore
        a.elbow = _pair(rng, 0, 60)
        a.head_pitch = u(-40, 0)
    elif action == "free":
        a.bend, a.lean, a.twist = u(-15, 60), u(-20, 20), u(-45, 45)
        a.sh_flex, a.sh_abd = _pair(rng, -40, 180), _pair(rng, 0, 160)
        a.sh_rot, a.elbow = _pair(rng, -70, 70), _pair(rng, 0, 150)
        a.hip_flex, a.hip_abd = _pair(rng, -25, 100), _pair(rng, -10, 45)
        a.hip_rot, a.knee = _pair(rng, -25, 25), _pair(rng, 0, 130)
    elif action != "standing":
        raise ValueError(f"unknown action {action!r}; expected one of {ACTIONS}")
    return a


def _limb_chain(
    frame: np.ndarray,
    side: float,
    flex: float,
    abd: float,
    rot: float,
    bend: float,
    l1: float,
    l2: float,
    backwards: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Two-segment limb from its root: (root->middle, root->end) offsets in world axes."""
    m = frame @ _rx(side * np.radians(abd)) @ _ry(-np.radians(flex)) @ _rz(side * np.radians(rot))
    b = np.radians(bend)
    lower = np.array([-np.sin(b) if backwards else np.sin(b), 0.0, -np.cos(b)])
    mid = m @ np.array([0.0, 0.0, -l1])
    return mid, mid + m @ (lower * l2)


def sample_pose(
    rng: np.random.Generator, action: str | None = None, height: float | None = None
) -> np.ndarray:
    """One person's CMU14 joints (14, 3) standing on z = 0 at the origin, facing +x."""
    if action is None:
        action = ACTIONS[int(rng.choice(len(ACTIONS), p=ACTION_WEIGHTS))]
    h = float(rng.uniform(1.5, 2.0)) if height is None else float(height)
    var = lambda: h * float(rng.uniform(0.95, 1.05))  # noqa: E731  per-segment variation
    a = _sample_angles(rng, action)
    j = np.zeros((NUM_JOINTS, 3))
    pelvis = np.zeros(3)
    torso = _rz(np.radians(a.twist)) @ _ry(np.radians(a.bend)) @ _rx(np.radians(a.lean))
    neck = pelvis + torso @ np.array([0.0, 0.0, _TORSO * var()])
    j[0] = neck
    head = torso @ _ry(np.radians(a.head_pitch)) @ _rz(np.radians(a.head_yaw))
    j[1] = neck + head @ np.array([_HEAD_FWD * h, 0.0, _HEAD_UP * var()])
    sh_half, hip_half = _SHOULDER_HALF * var(), _HIP_HALF * var()
    for i, side in ((0, -1.0), (1, 1.0)):  # 0 right (-y), 1 left (+y)
        shoulder = neck + torso @ np.array([0.0, side * sh_half, -0.02 * h])
        elbow, wrist = _limb_chain(
            torso,
            side,
            a.sh_flex[i],
            a.sh_abd[i],
            a.sh_rot[i],
            a.elbow[i],
            _UPPER_ARM * var(),
            _FOREARM * var(),
            False,
        )
        hip = pelvis + np.array([0.0, side * hip_half, 0.0])
        knee, ankle = _limb_chain(
            np.eye(3),
            side,
            a.hip_flex[i],
            a.hip_abd[i],
            a.hip_rot[i],
            a.knee[i],
            _THIGH * var(),
            _SHANK * var(),
            True,
        )
        base = 2 if i == 0 else 5
        j[base], j[base + 1], j[base + 2] = shoulder, shoulder + elbow, shoulder + wrist
        base = 8 if i == 0 else 11
        j[base], j[base + 1], j[base + 2] = hip, hip + knee, hip + ankle
    lift = max(clear - j[k, 2] for k, clear in _FLOOR_CLEARANCE.items())
    lift = max(lift, float(np.max(0.03 - j[:, 2])))
    j[:, 2] += lift
    return j


def place(joints: np.ndarray, xy: tuple[float, float], yaw: float) -> np.ndarray:
    """Rotate a pose (14, 3) about its pelvis by `yaw` and move its pelvis to `xy`."""
    pelvis = 0.5 * (joints[8] + joints[11])
    out = (joints - [pelvis[0], pelvis[1], 0.0]) @ _rz(yaw).T
    out[:, :2] += np.asarray(xy)
    return out


def body_points(joints: np.ndarray) -> np.ndarray:
    """Points along every limb (joints + 2 interior points per limb + torso centre), (N, 3)."""
    a = joints[[i for i, _ in CMU14_LIMBS]]
    b = joints[[k for _, k in CMU14_LIMBS]]
    torso = 0.5 * (joints[0] + 0.5 * (joints[8] + joints[11]))
    return np.concatenate([joints, a + (b - a) / 3, a + 2 * (b - a) / 3, torso[None]])


def min_body_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest distance between the sampled body points of two poses (metres)."""
    pa, pb = body_points(a), body_points(b)
    return float(np.sqrt(((pa[:, None] - pb[None]) ** 2).sum(-1)).min())


def sample_scene(
    rng: np.random.Generator,
    num_people: int,
    center: Sequence[float],
    half_extent: Sequence[float],
    min_gap: float = 0.18,
    max_tries: int = 60,
) -> np.ndarray:
    """Up to `num_people` poses (P, 14, 3) placed uniformly in the rectangle around `center`.

    A new person is rejected while any of its body points comes closer than `min_gap` to
    another person's (no interpenetration); after `max_tries` the scene keeps fewer people.
    """
    people: list[np.ndarray] = []
    for _ in range(num_people):
        for _ in range(max_tries):
            xy = (
                center[0] + rng.uniform(-half_extent[0], half_extent[0]),
                center[1] + rng.uniform(-half_extent[1], half_extent[1]),
            )
            pose = place(sample_pose(rng), xy, float(rng.uniform(0, 2 * np.pi)))
            if all(min_body_distance(pose, other) >= min_gap for other in people):
                people.append(pose)
                break
    if not people:
        return np.zeros((0, NUM_JOINTS, 3))
    return np.stack(people)
