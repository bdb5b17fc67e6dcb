"""Skeleton layouts: CMU14 joints and limbs (PAFs), colours, and conversions from other layouts.

This is the one table every part of light3dpose uses. CMU14 is the paper's layout: the 12 joints
of arms and legs plus neck and nose, with 13 limbs forming a tree rooted at the neck.
A joint that a source layout lacks (or that has score <= 0) becomes NaN ("missing"), never zero.
"""

from __future__ import annotations

from typing import Final

import numpy as np

CMU14_JOINTS: Final[tuple[str, ...]] = (
    "neck",
    "nose",
    "r_shoulder",
    "r_elbow",
    "r_wrist",
    "l_shoulder",
    "l_elbow",
    "l_wrist",
    "r_hip",
    "r_knee",
    "r_ankle",
    "l_hip",
    "l_knee",
    "l_ankle",
)
NUM_JOINTS: Final[int] = len(CMU14_JOINTS)
NECK: Final[int] = 0

# The 13 limbs (PAFs), ordered as a tree from the neck: every limb's first joint is already
# reached by an earlier limb (or is the neck). The decoder relies on this order.
CMU14_LIMBS: Final[tuple[tuple[int, int], ...]] = (
    (0, 1),  # neck - nose
    (0, 2),  # neck - r_shoulder
    (2, 3),  # r_shoulder - r_elbow
    (3, 4),  # r_elbow - r_wrist
    (0, 5),  # neck - l_shoulder
    (5, 6),  # l_shoulder - l_elbow
    (6, 7),  # l_elbow - l_wrist
    (0, 8),  # neck - r_hip
    (8, 9),  # r_hip - r_knee
    (9, 10),  # r_knee - r_ankle
    (0, 11),  # neck - l_hip
    (11, 12),  # l_hip - l_knee
    (12, 13),  # l_knee - l_ankle
)
NUM_LIMBS: Final[int] = len(CMU14_LIMBS)

# One fixed standing person (14, 3), CMU14 order, metres, facing +y, feet at z = 0: the template
# that tests and benchmarks scale, jitter and place (read-only).
STANDING_TEMPLATE: Final[np.ndarray] = np.array(
    [
        [0.00, 0.00, 1.50],
        [0.00, 0.09, 1.64],  # neck, nose
        [-0.19, 0.00, 1.47],
        [-0.23, 0.02, 1.18],
        [-0.25, 0.08, 0.93],  # right arm
        [0.19, 0.00, 1.47],
        [0.23, 0.02, 1.18],
        [0.25, 0.08, 0.93],  # left arm
        [-0.10, 0.00, 0.97],
        [-0.11, 0.03, 0.53],
        [-0.12, 0.00, 0.09],  # right leg
        [0.10, 0.00, 0.97],
        [0.11, 0.03, 0.53],
        [0.12, 0.00, 0.09],  # left leg
    ]
)
STANDING_TEMPLATE.setflags(write=False)

NOMINAL_LIMB_LENGTH: Final[tuple[float, ...]] = tuple(
    float(np.linalg.norm(STANDING_TEMPLATE[a] - STANDING_TEMPLATE[b])) for a, b in CMU14_LIMBS
)
"""Metres per limb (CMU14_LIMBS order) of the 1.75 m template: a scale for searches near a joint."""

# Body parts for PCP (Dong et al. 2019 grouping), as limb indices into CMU14_LIMBS.
PCP_PARTS: Final[dict[str, tuple[int, ...]]] = {
    "head": (0,),
    "torso": (7, 10),
    "upper_arm": (2, 5),
    "lower_arm": (3, 6),
    "upper_leg": (8, 11),
    "lower_leg": (9, 12),
}

# RGB in [0, 1] per limb: right side warm, left side cool, head/torso neutral.
LIMB_COLORS: Final[tuple[tuple[float, float, float], ...]] = (
    (1.00, 1.00, 1.00),
    (1.00, 0.33, 0.00),
    (1.00, 0.60, 0.00),
    (1.00, 0.85, 0.00),
    (0.00, 0.60, 1.00),
    (0.00, 0.80, 0.90),
    (0.30, 1.00, 0.90),
    (0.90, 0.20, 0.20),
    (0.85, 0.10, 0.40),
    (0.70, 0.00, 0.50),
    (0.20, 0.40, 1.00),
    (0.30, 0.20, 0.90),
    (0.45, 0.10, 0.75),
)

_PERSON_PALETTE: Final[tuple[tuple[float, float, float], ...]] = (
    (0.90, 0.10, 0.10),
    (0.10, 0.60, 0.95),
    (0.15, 0.80, 0.25),
    (0.95, 0.75, 0.05),
    (0.70, 0.25, 0.90),
    (0.05, 0.85, 0.85),
    (1.00, 0.50, 0.05),
    (0.95, 0.40, 0.70),
    (0.55, 0.75, 0.15),
    (0.40, 0.40, 1.00),
    (0.60, 0.35, 0.20),
    (0.75, 0.75, 0.75),
)


def person_color(person_id: int) -> tuple[float, float, float]:
    """A stable RGB colour (0..1) for a person or track id."""
    return _PERSON_PALETTE[int(person_id) % len(_PERSON_PALETTE)]


# Source joint index for each CMU14 joint; None = the layout lacks it.
# "coco17" has no neck: it is derived as the shoulders' midpoint (see to_cmu14).
_TO_CMU14: Final[dict[str, tuple[int | None, ...]]] = {
    "cmu14": tuple(range(14)),
    # OpenPose COCO-18: nose, neck, r_sho, r_elb, r_wri, l_sho, l_elb, l_wri, r_hip, r_knee,
    # r_ank, l_hip, l_knee, l_ank, r_eye, l_eye, r_ear, l_ear
    "coco18": (1, 0, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13),
    # COCO-17: nose, l_eye, r_eye, l_ear, r_ear, l_sho, r_sho, l_elb, r_elb, l_wri, r_wri,
    # l_hip, r_hip, l_knee, r_knee, l_ank, r_ank
    "coco17": (None, 0, 6, 8, 10, 5, 7, 9, 12, 14, 16, 11, 13, 15),
    # OpenPose BODY25: nose, neck, r_sho, r_elb, r_wri, l_sho, l_elb, l_wri, mid_hip, r_hip,
    # r_knee, r_ank, l_hip, l_knee, l_ank, eyes, ears, feet
    "body25": (1, 0, 2, 3, 4, 5, 6, 7, 9, 10, 11, 12, 13, 14),
    # CMU Panoptic coco19: neck, nose, body_center, l_sho, l_elb, l_wri, l_hip, l_knee, l_ank,
    # r_sho, r_elb, r_wri, r_hip, r_knee, r_ank, l_eye, l_ear, r_eye, r_ear
    "panoptic19": (0, 1, 9, 10, 11, 3, 4, 5, 12, 13, 14, 6, 7, 8),
}
LAYOUT_SIZES: Final[dict[str, int]] = {
    "cmu14": 14,
    "coco18": 18,
    "coco17": 17,
    "body25": 25,
    "panoptic19": 19,
}
LAYOUTS: Final[tuple[str, ...]] = tuple(_TO_CMU14)


class LayoutError(ValueError):
    """An unknown layout name or keypoints of the wrong shape."""


def to_cmu14(joints: np.ndarray, layout: str) -> np.ndarray:
    """Convert (J, D) joints of `layout` to (14, D) CMU14 joints.

    The last column is a score/confidence: a joint with score <= 0 or any non-finite value is
    missing. Missing joints come out as rows of NaN. For coco17 the neck is the midpoint of the
    two shoulders (score = the lower of theirs) when both are present.
    """
    if layout not in _TO_CMU14:
        raise LayoutError(f"unknown layout {layout!r}; expected one of {', '.join(LAYOUTS)}")
    arr = np.asarray(joints, dtype=np.float64)
    expected = LAYOUT_SIZES[layout]
    if arr.ndim != 2 or arr.shape[0] != expected or arr.shape[1] < 2:
        raise LayoutError(f"layout {layout!r} expects keypoints of shape ({expected}, D>=2), got {arr.shape}")
    valid = np.all(np.isfinite(arr), axis=1) & (arr[:, -1] > 0)
    out = np.full((NUM_JOINTS, arr.shape[1]), np.nan)
    for dst, src in enumerate(_TO_CMU14[layout]):
        if src is not None and valid[src]:
            out[dst] = arr[src]
    if layout == "coco17" and valid[5] and valid[6]:
        out[NECK] = 0.5 * (arr[5] + arr[6])
        out[NECK, -1] = min(arr[5, -1], arr[6, -1])
    return out


def missing_mask(joints: np.ndarray) -> np.ndarray:
    """True where a (…, 14, D) joint array holds a missing (NaN) joint."""
    return ~np.all(np.isfinite(joints), axis=-1)
