"""C3D files (ezc3d): one point per joint and person, labelled `P<id>_<joint>`.

Every person ever seen in the run has its 14 points in every frame; where the person is absent
or a joint missing, the point is NaN (stored as C3D floats, read back as NaN). POINT:RATE is the set
rate, POINT:UNITS the chosen units; axes as the TRC's (`series.AXES`; C3D tools mostly expect
z up: `world`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..layout import CMU14_JOINTS
from ..outfiles import atomic_output
from .series import People, convert


def point_labels(ids: list[int]) -> list[str]:
    return [f"P{pid}_{joint}" for pid in ids for joint in CMU14_JOINTS]


def write_c3d(path: str | Path, people: People, rate: float, units: str = "m", axes: str = "world") -> Path:
    """Write every person of `people` into one C3D file, atomically."""
    import ezc3d

    path = Path(path)
    ids = people.ids
    frames = len(people.stamps_ns)
    xyz = np.full((len(ids) * len(CMU14_JOINTS), frames, 3), np.nan)
    for k, pid in enumerate(ids):
        j = convert(people.joints(pid), units, axes)  # (frames, 14, 3)
        xyz[k * len(CMU14_JOINTS) : (k + 1) * len(CMU14_JOINTS)] = j.transpose(1, 0, 2)
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = np.array([rate])
    c3d["parameters"]["POINT"]["LABELS"]["value"] = tuple(point_labels(ids))
    c3d["parameters"]["POINT"]["UNITS"]["value"] = (units,)
    points = np.ones((4, xyz.shape[0], frames))
    points[:3] = xyz.transpose(2, 0, 1)  # (3, points, frames)
    c3d["data"]["points"] = points
    with atomic_output(path) as tmp:
        c3d.write(str(tmp))
    return path
