"""The 2D stage's input: an image resized keeping its aspect ratio into the network input (placed
at the top-left, padded at the right and bottom), maps at STRIDE input pixels. One rule for the
2D stage and for the synthetic maps that stand in for it."""

from __future__ import annotations

from typing import Final

import numpy as np

STRIDE: Final[int] = 8
"""Input pixels per map pixel."""
FULL_INPUT: Final[tuple[int, int]] = (656, 368)
"""The 2D network's full input (width, height); the speed profiles may choose a smaller one."""


def letterbox_affine(
    image_size: tuple[int, int],
    input_size: tuple[int, int] = FULL_INPUT,
    stride: int = STRIDE,
    whole_pixels: bool = True,
) -> tuple[tuple[int, int], np.ndarray]:
    """Resized (w, h) inside the input (w, h) keeping the aspect ratio, and map->image A (2, 3).

    The image is resized to (w, h) (whole pixels) and placed at the input's top-left; input
    pixel x maps to image pixel (x + 0.5) * W0 / w - 0.5 (cv2.resize's convention, pixel centres
    at integers), and map pixel u to input pixel s u + (s - 1) / 2, its centre (the training
    targets were made at full size and area-downsampled). `whole_pixels=False` takes the exact
    scale on both axes instead of W0 / w and H0 / h: the synthetic maps' idealized resize (up to
    0.02 image pixels from the real one), which the shipped models were trained and measured on.
    """
    (w0, h0), (wi, hi) = image_size, input_size
    scale = min(wi / w0, hi / h0)
    w = int(min(wi, max(1, round(w0 * scale))))
    h = int(min(hi, max(1, round(h0 * scale))))
    sx, sy = (w0 / w, h0 / h) if whole_pixels else (1 / scale, 1 / scale)
    half = (stride - 1) / 2 + 0.5  # s u + (s - 1) / 2, + 0.5 for the resize's convention
    a = np.array([[stride * sx, 0.0, half * sx - 0.5], [0.0, stride * sy, half * sy - 0.5]])
    return (w, h), a
