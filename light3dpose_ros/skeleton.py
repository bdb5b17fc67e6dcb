"""The result type every stage hands on: one 3D person in CMU14 order, world metres."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .layout import NUM_JOINTS


@dataclass
class Skeleton3D:
    """One person. Missing joints are NaN in `joints` and 0 in `joint_scores`, never zeros."""

    joints: np.ndarray                      # (14, 3) world metres, NaN = missing
    joint_scores: np.ndarray                # (14,) peak scores, 0 = missing
    score: float                            # person score (decoder's assembly score)
    id: int = -1                            # track id (-1 = untracked)
    layout: str = "cmu14"
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.joints = np.asarray(self.joints, dtype=np.float64).reshape(NUM_JOINTS, 3)
        self.joint_scores = np.asarray(self.joint_scores, dtype=np.float64).reshape(NUM_JOINTS)

    @property
    def valid(self) -> np.ndarray:
        """(14,) True where the joint was found."""
        return np.all(np.isfinite(self.joints), axis=1)

    @property
    def num_joints(self) -> int:
        return int(self.valid.sum())

    def to_json(self) -> dict:
        """`{"id", "score", "joints": [[x, y, z, score] or null, ...]}` (the lift output)."""
        joints = [None if not ok else [float(x) for x in p] + [float(s)]
                  for ok, p, s in zip(self.valid, self.joints, self.joint_scores)]
        return {"id": int(self.id), "score": float(self.score), "joints": joints}
