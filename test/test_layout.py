"""Layouts: CMU14 tables and conversions keep missing joints missing."""

from __future__ import annotations

import numpy as np
import pytest

from light3dpose_ros.layout import (
    CMU14_JOINTS,
    CMU14_LIMBS,
    LAYOUT_SIZES,
    LIMB_COLORS,
    LayoutError,
    missing_mask,
    to_cmu14,
)


def test_cmu14_tables():
    assert CMU14_JOINTS[:2] == ("neck", "nose") and len(CMU14_JOINTS) == 14
    assert len(CMU14_LIMBS) == 13 == len(LIMB_COLORS)
    reached = {0}
    for a, b in CMU14_LIMBS:  # a tree from the neck, in decoding order
        assert a in reached and b not in reached
        reached.add(b)
    assert reached == set(range(14))


def _named(layout: str, names: list[str]) -> np.ndarray:
    """Keypoints whose x encodes the source index, all with score 1."""
    n = LAYOUT_SIZES[layout]
    return np.stack([np.arange(n, dtype=float), np.zeros(n), np.ones(n)], axis=1)


@pytest.mark.parametrize(
    "layout, expect_src",
    [
        ("coco18", [1, 0, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13]),
        ("body25", [1, 0, 2, 3, 4, 5, 6, 7, 9, 10, 11, 12, 13, 14]),
        ("panoptic19", [0, 1, 9, 10, 11, 3, 4, 5, 12, 13, 14, 6, 7, 8]),
    ],
)
def test_conversion_tables(layout, expect_src):
    out = to_cmu14(_named(layout, []), layout)
    assert out[:, 0].tolist() == expect_src


def test_coco17_neck_is_shoulder_midpoint_and_missing_stays_missing():
    kp = _named("coco17", [])
    out = to_cmu14(kp, "coco17")
    assert out[0, 0] == pytest.approx(5.5)  # midpoint of l_sho (5) and r_sho (6)
    assert out[2, 0] == 6 and out[5, 0] == 5 and out[1, 0] == 0
    kp[6, 2] = 0.0  # r_shoulder missing -> no neck, no r_shoulder
    out = to_cmu14(kp, "coco17")
    assert missing_mask(out)[[0, 2]].all() and not missing_mask(out)[5]
    assert np.isnan(out[0]).all()  # missing is NaN, never zero


def test_panoptic_negative_confidence_is_missing():
    kp = np.ones((19, 4))
    kp[8] = [0, 0, 0, -1]  # l_ankle missing in Panoptic
    out = to_cmu14(kp, "panoptic19")
    assert missing_mask(out).tolist() == [i == 13 for i in range(14)]


def test_bad_layout_and_shape():
    with pytest.raises(LayoutError, match="unknown layout 'coco19'"):
        to_cmu14(np.zeros((19, 3)), "coco19")
    with pytest.raises(LayoutError, match=r"expects keypoints of shape \(18, D>=2\)"):
        to_cmu14(np.zeros((17, 3)), "coco18")
