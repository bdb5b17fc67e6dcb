"""OpenPose-style greedy grouping of one view's 2D maps into 2D skeletons (numpy, OpenCV).

Peaks are the 3x3 local maxima of each CMU14 heatmap; limbs are scored by the PAF line integral
between two peaks and taken best first along the CMU14 tree. Used to look at the 2D stage
(`light3dpose detect2d`) and to find people in single views (`calibrate people`); the 3D
pipeline groups people in the volume instead (decode/skeletons.py).
"""

from __future__ import annotations

import cv2
import numpy as np

from ..layout import CMU14_LIMBS, NUM_JOINTS


def find_peaks(heatmap: np.ndarray, threshold: float = 0.3) -> np.ndarray:
    """(K, 3) [u, v, score] of 3x3 local maxima above threshold in one (h, w) map."""
    dil = cv2.dilate(heatmap.astype(np.float32), np.ones((3, 3), np.uint8))
    vs, us = np.nonzero((heatmap >= dil) & (heatmap > threshold))
    return np.stack([us, vs, heatmap[vs, us]], axis=1).astype(np.float64) if len(us) else np.zeros((0, 3))


def limb_score(paf_xy: np.ndarray, a: np.ndarray, b: np.ndarray, samples: int = 10) -> float:
    """Mean of PAF . unit(b - a) at `samples` points from map point a to b (-1 when a == b)."""
    d = b - a
    length = float(np.hypot(*d))
    if length < 1e-6:
        return -1.0
    pts = a[None] + np.linspace(0.0, 1.0, samples)[:, None] * d[None]
    h, w = paf_xy.shape[-2:]
    u = np.clip(np.rint(pts[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.rint(pts[:, 1]).astype(int), 0, h - 1)
    return float(((paf_xy[0, v, u] * d[0] + paf_xy[1, v, u] * d[1]) / length).mean())


def group_skeletons_2d(
    heat: np.ndarray, paf: np.ndarray, threshold: float = 0.3, min_paf: float = 0.2, min_joints: int = 4
) -> list[np.ndarray]:
    """OpenPose-style greedy grouping along the CMU14 tree; each person (14, 3) [u, v, score] in
    map pixels, NaN rows for missing joints."""
    peaks = [find_peaks(heat[j], threshold) for j in range(NUM_JOINTS)]
    owner: list[dict[int, int]] = [dict() for _ in range(NUM_JOINTS)]  # peak index -> person
    people: list[np.ndarray] = []
    for k, (ja, jb) in enumerate(CMU14_LIMBS):
        cands = sorted(
            (
                (limb_score(paf[k], pa[:2], pb[:2]), i, j)
                for i, pa in enumerate(peaks[ja])
                for j, pb in enumerate(peaks[jb])
            ),
            reverse=True,
        )
        used_a, used_b = set(), set()
        for score, i, j in cands:
            if score < min_paf or i in used_a or j in used_b or j in owner[jb]:
                continue
            used_a.add(i)
            used_b.add(j)
            if i not in owner[ja]:
                owner[ja][i] = len(people)
                people.append(np.full((NUM_JOINTS, 3), np.nan))
                people[-1][ja] = peaks[ja][i]
            p = owner[ja][i]
            owner[jb][j] = p
            people[p][jb] = peaks[jb][j]
    return [p for p in people if np.isfinite(p[:, 0]).sum() >= min_joints]


__all__ = ["find_peaks", "group_skeletons_2d", "limb_score"]
