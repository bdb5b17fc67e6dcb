"""The two types every stage hands on (see docs/architecture.md, "Map contract").

- `ViewMaps`: one camera's 2D maps, the hand-off between the 2D half and the volumetric half.
  The same contract holds for the pretrained 2D network's output, the synthetic renderer's
  output and the maps `lift` renders from 2D keypoints.
- `Skeleton3D`: the result, one 3D person in CMU14 order, world metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import Camera
from .layout import NUM_JOINTS, NUM_LIMBS


@dataclass
class ViewMaps:
    """CMU14 maps of one view at stride 8, with the affine back to image pixels."""

    camera: Camera  # the camera (intrinsics may come from CameraInfo)
    heatmaps: np.ndarray  # (14, h, w) float32, CMU14 order
    pafs: np.ndarray  # (13, 2, h, w) float32, CMU14_LIMBS order, (x, y) map directions
    map_to_image: np.ndarray  # (2, 3): image (x, y) = A @ (u, v, 1); pixel centres at integers
    stamp_ns: int = 0

    def __post_init__(self) -> None:
        h, w = self.heatmaps.shape[-2:]
        if self.heatmaps.shape != (NUM_JOINTS, h, w):
            raise ValueError(f"heatmaps: expected ({NUM_JOINTS}, h, w), got {self.heatmaps.shape}")
        if self.pafs.shape != (NUM_LIMBS, 2, h, w):
            raise ValueError(f"pafs: expected ({NUM_LIMBS}, 2, {h}, {w}), got {self.pafs.shape}")
        self.map_to_image = np.asarray(self.map_to_image, dtype=np.float64).reshape(2, 3)

    @property
    def shape(self) -> tuple[int, int]:
        return self.heatmaps.shape[-2], self.heatmaps.shape[-1]


@dataclass
class Skeleton3D:
    """One person. Missing joints are NaN in `joints` and 0 in `joint_scores`, never zeros."""

    joints: np.ndarray  # (14, 3) world metres, NaN = missing
    joint_scores: np.ndarray  # (14,) peak scores, 0 = missing
    score: float  # person score (decoder's assembly score)
    id: int = -1  # track id (-1 = untracked)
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
        joints = [
            None if not ok else [float(x) for x in p] + [float(s)]
            for ok, p, s in zip(self.valid, self.joints, self.joint_scores)
        ]
        return {"id": int(self.id), "score": float(self.score), "joints": joints}
