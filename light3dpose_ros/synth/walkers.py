"""Walking people as ground truth: a small gait model (legs, arms, bobbing) on waypoint paths.

The tracking benchmark (`eval/tracking/`) builds its sequences from these walkers, and tests
use them wherever a person must move plausibly from frame to frame (e.g. lift's stable ids).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..layout import NUM_JOINTS


def gait_pose(height: float, phase: float, speed: float) -> np.ndarray:
    """(14, 3) CMU14 joints in the body frame (x forward, y left, z up, feet near z=0)."""
    amp = min(speed / 1.3, 1.2)  # swing grows with walking speed
    s = math.sin(phase)
    bob = 0.015 * amp * math.cos(2 * phase)
    hip_z = 0.53 * height + bob
    neck = np.array([0.02 * amp, 0.0, 0.82 * height + bob])
    j = np.zeros((NUM_JOINTS, 3))
    j[0] = neck
    j[1] = neck + [0.05 * height, 0.0, 0.095 * height]
    thigh, shank = 0.245 * height, 0.245 * height
    upper, fore = 0.172 * height, 0.150 * height
    sides = ((-1.0, (2, 3, 4, 8, 9, 10)), (1.0, (5, 6, 7, 11, 12, 13)))  # right, left
    for side, (sh, el, wr, hp, kn, an) in sides:
        leg = math.radians(25.0) * amp * s * (-side)  # right leg forward when s > 0
        knee = math.radians(5 + 35 * amp * max(0.0, math.sin(phase * (-side) + 1.2)))
        j[hp] = [0.0, side * 0.057 * height, hip_z]
        j[kn] = j[hp] + thigh * np.array([math.sin(leg), 0.0, -math.cos(leg)])
        j[an] = j[kn] + shank * np.array([math.sin(leg - knee), 0.0, -math.cos(leg - knee)])
        arm = -0.7 * leg
        elbow = math.radians(15 + 15 * amp)
        j[sh] = neck + [0.0, side * 0.115 * height, -0.02 * height]
        j[el] = j[sh] + upper * np.array([math.sin(arm), 0.0, -math.cos(arm)])
        j[wr] = j[el] + fore * np.array([math.sin(arm + elbow), 0.0, -math.cos(arm + elbow)])
    return j


@dataclass
class Walker:
    """A person following waypoints at a constant speed (stands still when speed is 0)."""

    waypoints: list[tuple[float, float]]
    speed: float = 1.3
    height: float = 1.75
    start: float = 0.0  # seconds before which the person stands at waypoint 0
    phase0: float = 0.0

    def position(self, t: float) -> tuple[np.ndarray, float, float]:
        """xy, heading (rad) and current speed at time t (stops at the last waypoint)."""
        pts = np.asarray(self.waypoints, dtype=np.float64)
        dist = max(0.0, t - self.start) * self.speed
        seg = np.diff(pts, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        for p, d, L in zip(pts[:-1], seg, lengths):
            if dist <= L and L > 0:
                speed = self.speed if t >= self.start else 0.0
                return p + d * (dist / L), math.atan2(d[1], d[0]), speed
            dist -= L
        last = seg[-1] if len(seg) else np.array([1.0, 0.0])
        return pts[-1], math.atan2(last[1], last[0]), 0.0

    def joints(self, t: float) -> np.ndarray:
        xy, yaw, v = self.position(t)
        stride_hz = 0.45 + 0.35 * v  # ~0.9 Hz gait cycle at 1.3 m/s
        walked = max(0.0, t - self.start)
        phase = self.phase0 + 2 * math.pi * stride_hz * walked if v > 0 else self.phase0
        body = gait_pose(self.height, phase, v)
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return body @ rot.T + np.array([xy[0], xy[1], 0.0])
