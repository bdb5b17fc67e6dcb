"""A contact sheet: every view of one synchronized set with the 3D skeletons projected into it.

The quickest visual check of a whole pipeline (calibration, 2D stage, volumetric stage,
decoder): the projected skeletons must lie on the people in every view.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from ..geometry import Camera
from ..layout import CMU14_LIMBS, person_color
from ..types import Skeleton3D


def _bgr(rgb: Sequence[float]) -> tuple[int, int, int]:
    return int(255 * rgb[2]), int(255 * rgb[1]), int(255 * rgb[0])


def draw_skeletons(image: np.ndarray, camera: Camera, skeletons: Sequence[Skeleton3D]) -> np.ndarray:
    """A copy of `image` (BGR, the camera's size) with every skeleton projected onto it."""
    out = image.copy()
    scale = max(1.0, min(out.shape[:2]) / 360.0)
    for index, person in enumerate(skeletons):
        color = _bgr(person_color(person.id if person.id >= 0 else index))
        uv, in_front = camera.project(np.nan_to_num(person.joints, nan=0.0))
        limit = 4.0 * max(out.shape[:2])  # far outside the image: not drawn (cv2 needs int32)
        ok = (
            person.valid
            & in_front
            & np.all(np.isfinite(uv), axis=1)
            & np.all(np.abs(np.nan_to_num(uv)) < limit, axis=1)
        )
        pts = [(int(round(u)), int(round(v))) for u, v in np.clip(np.nan_to_num(uv), -limit, limit)]
        for a, b in CMU14_LIMBS:
            if ok[a] and ok[b]:
                cv2.line(out, pts[a], pts[b], color, max(1, int(round(2 * scale))), cv2.LINE_AA)
        for j in np.flatnonzero(ok):
            cv2.circle(out, pts[j], max(2, int(round(3 * scale))), color, -1, cv2.LINE_AA)
        if ok[0]:
            cv2.putText(
                out,
                f"{person.id if person.id >= 0 else index}",
                (pts[0][0] + 4, pts[0][1] - 6),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.5 * scale,
                color,
                max(1, int(scale)),
                cv2.LINE_AA,
            )
    return out


def contact_sheet(
    images: Mapping[str, np.ndarray],
    cameras: Mapping[str, Camera],
    skeletons: Sequence[Skeleton3D],
    caption: str = "",
    tile_width: int = 640,
) -> np.ndarray:
    """One BGR image: the views in a grid (sorted by name), skeletons drawn, names captioned."""
    names = sorted(images)
    if not names:
        raise ValueError("contact sheet: no images")
    tiles = []
    for name in names:
        drawn = draw_skeletons(images[name], cameras[name], skeletons)
        h, w = drawn.shape[:2]
        tile = cv2.resize(
            drawn, (tile_width, max(1, round(h * tile_width / w))), interpolation=cv2.INTER_AREA
        )
        cv2.putText(tile, name, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 4, cv2.LINE_AA)
        cv2.putText(tile, name, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    tile_h = max(t.shape[0] for t in tiles)
    cols = math.ceil(math.sqrt(len(tiles)))
    rows = math.ceil(len(tiles) / cols)
    sheet = np.full((rows * tile_h + 32, cols * tile_width, 3), 32, np.uint8)
    for i, tile in enumerate(tiles):
        r, c = divmod(i, cols)
        sheet[r * tile_h : r * tile_h + tile.shape[0], c * tile_width : (c + 1) * tile_width] = tile
    text = caption or f"{len(skeletons)} people"
    cv2.putText(
        sheet, text, (8, sheet.shape[0] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA
    )
    return sheet


def save_contact_sheet(path: str | Path, sheet: np.ndarray) -> Path:
    from ..outfiles import atomic_output

    path = Path(path)
    with atomic_output(path) as tmp:  # renamed into place once written
        if not cv2.imwrite(str(tmp), sheet):
            raise OSError(f"{path}: could not write the contact sheet (is the suffix .png?)")
    return path
