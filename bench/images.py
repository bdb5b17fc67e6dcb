"""Demo images for the benchmarks: read as BGR, optionally resized, and refused by name when a
file is missing or unreadable (cv2.imread returns None there, which would fail later and far
from its cause)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def read_image(path: Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """The BGR image at path, resized to size = (width, height) with INTER_AREA when given."""
    image = cv2.imread(str(path))
    if image is None:
        raise FileNotFoundError(f"{path}: missing or not readable as an image")
    if size is not None:
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return np.asarray(image)
