"""View-invariant input features from CMU14 2D maps (docs/features.md).

Raw 2D PAF vectors from differently oriented cameras cannot be averaged. Modes:
- "paf3d" (default, 14 + 39 = 53 channels): the 14 heatmaps, and each 2D PAF (px, py) lifted to
  the world vector px * (camera x axis) + py * (camera y axis) = R^T @ [px, py, 0]. It is the
  limb direction's component perpendicular to the viewing ray (up to the 2D normalisation), so the
  mean over views points along the 3D limb; it is linear per view, so it commutes with sampling.
  Channel layout matches the network output: 14 + 3 * limb + (x, y, z).
- "pafmag" (14 + 13 = 27): heatmaps and |PAF| per limb (direction-free).
- "heat" (14): heatmaps only.
- "raw2d" (14 + 26 = 40): heatmaps and the raw 2D PAFs (view-dependent; for comparison only).
The learned-feature mode (the Reduction output) needs no conversion: its maps go to `unproject`
as they are.

Assumes map axes parallel to the image axes (the 2D stage's affine is scale + offset).
"""

from __future__ import annotations

import torch

from ..layout import NUM_JOINTS, NUM_LIMBS

FEATURE_MODES = ("paf3d", "pafmag", "heat", "raw2d")


def num_features(mode: str) -> int:
    """Channels of `view_features(..., mode)`."""
    sizes = {
        "paf3d": NUM_JOINTS + 3 * NUM_LIMBS,
        "pafmag": NUM_JOINTS + NUM_LIMBS,
        "heat": NUM_JOINTS,
        "raw2d": NUM_JOINTS + 2 * NUM_LIMBS,
    }
    if mode not in sizes:
        raise ValueError(f"unknown feature mode {mode!r}; expected one of {FEATURE_MODES}")
    return sizes[mode]


def view_features(
    heat: torch.Tensor, paf: torch.Tensor, R: torch.Tensor | None, mode: str = "paf3d"
) -> torch.Tensor:
    """heat (B, V, 14, h, w), paf (B, V, 13, 2, h, w), R (B, V, 3, 3) world->camera
    (only "paf3d" uses it) -> features (B, V, C, h, w), C = num_features(mode)."""
    num_features(mode)
    B, V, J, h, w = heat.shape
    if J != NUM_JOINTS or paf.shape != (B, V, NUM_LIMBS, 2, h, w):
        raise ValueError(
            f"view_features: expected heat (B, V, {NUM_JOINTS}, h, w) and paf "
            f"(B, V, {NUM_LIMBS}, 2, h, w), got {tuple(heat.shape)} and "
            f"{tuple(paf.shape)}"
        )
    if mode == "heat":
        return heat
    if mode == "pafmag":
        return torch.cat([heat, paf.norm(dim=3)], dim=2)
    if mode == "raw2d":
        return torch.cat([heat, paf.reshape(B, V, 2 * NUM_LIMBS, h, w)], dim=2)
    if R is None:
        raise ValueError("view_features: mode 'paf3d' needs the rotations R (B, V, 3, 3)")
    axes = R[..., :2, :].to(paf.dtype)  # (B, V, 2, 3): camera x, y in world
    lifted = torch.einsum("bvlkhw,bvkc->bvlchw", paf, axes)  # (B, V, 13, 3, h, w)
    return torch.cat([heat, lifted.reshape(B, V, 3 * NUM_LIMBS, h, w)], dim=2)
