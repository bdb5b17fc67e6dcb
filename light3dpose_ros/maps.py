"""`ViewMaps`: one camera's 2D maps, the hand-off between the 2D half and the volumetric half.

The same contract holds for the pretrained 2D network's output, the synthetic renderer's output
and the maps `lift` renders from 2D keypoints (see docs/architecture.md, "Map contract").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import Camera
from .layout import NUM_JOINTS, NUM_LIMBS


@dataclass
class ViewMaps:
    """CMU14 maps of one view at stride 8, with the affine back to image pixels."""

    camera: Camera             # the camera (intrinsics may come from CameraInfo)
    heatmaps: np.ndarray       # (14, h, w) float32, CMU14 order
    pafs: np.ndarray           # (13, 2, h, w) float32, CMU14_LIMBS order, (x, y) map directions
    map_to_image: np.ndarray   # (2, 3): image (x, y) = A @ (u, v, 1); pixel centres at integers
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
