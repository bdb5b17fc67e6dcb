"""`light3dpose detect2d IMAGE... -o OUT.png`: the 2D stage's heatmaps, PAFs and greedy 2D
skeletons drawn over the images, for a person to look at."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from ..config import Views2DConfig
from ..decode.greedy2d import find_peaks, group_skeletons_2d
from ..layout import CMU14_LIMBS, LIMB_COLORS, NUM_JOINTS, person_color
from ..views2d import PRECISIONS, Views2D, as_bgr, map_to_image_points


def _bgr(rgb: tuple[float, float, float]) -> tuple[int, int, int]:
    return int(rgb[2] * 255), int(rgb[1] * 255), int(rgb[0] * 255)


def render_overlay(
    image: np.ndarray,
    heat: np.ndarray,
    paf: np.ndarray,
    a: np.ndarray,
    threshold: float = 0.3,
    width: int = 800,
) -> np.ndarray:
    """Two panels side by side: heatmaps + peaks | PAF magnitude (limb colours) + 2D skeletons."""
    image = as_bgr(image).astype(np.uint8)
    s = width / image.shape[1]
    size = (width, int(round(image.shape[0] * s)))
    base = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    disp = np.diag([s, s]) @ a
    disp[:, 2] += 0.5 * s - 0.5  # image -> display pixel centres

    def warp(m: np.ndarray) -> np.ndarray:
        return cv2.warpAffine(m.astype(np.float32), disp, size, flags=cv2.INTER_LINEAR)

    hmax = np.clip(warp(heat.max(axis=0)), 0, 1)
    colour = cv2.applyColorMap((hmax * 255).astype(np.uint8), cv2.COLORMAP_JET)
    alpha = np.clip(hmax * 1.5, 0, 0.8)[..., None]
    left = (base * (1 - alpha) + colour * alpha).astype(np.uint8)
    mags = np.linalg.norm(paf, axis=1)  # (13, h, w)
    paf_rgb = np.zeros((*size[::-1], 3), np.float32)
    for k in range(len(CMU14_LIMBS)):
        paf_rgb = np.maximum(
            paf_rgb, np.clip(warp(mags[k]), 0, 1)[..., None] * np.array(_bgr(LIMB_COLORS[k]), np.float32)
        )
    pa = np.clip(paf_rgb.max(axis=2, keepdims=True) / 255 * 1.2, 0, 0.85)
    right = (base * (1 - pa) + paf_rgb * pa).astype(np.uint8)
    for j in range(NUM_JOINTS):
        for u, v, _score in find_peaks(heat[j], threshold):
            x, y = map_to_image_points(np.array([u, v]), disp)
            cv2.circle(left, (int(round(x)), int(round(y))), 3, (255, 255, 255), -1, cv2.LINE_AA)
    for pid, person in enumerate(group_skeletons_2d(heat, paf, threshold)):
        xy = map_to_image_points(person[:, :2], disp)
        col = _bgr(person_color(pid))
        for ja, jb in CMU14_LIMBS:
            if np.isfinite(xy[[ja, jb]]).all():
                cv2.line(
                    right,
                    tuple(np.rint(xy[ja]).astype(int)),
                    tuple(np.rint(xy[jb]).astype(int)),
                    col,
                    2,
                    cv2.LINE_AA,
                )
        for x, y in xy[np.isfinite(xy[:, 0])]:
            cv2.circle(right, (int(round(x)), int(round(y))), 3, col, -1, cv2.LINE_AA)
    return np.concatenate([left, right], axis=1)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("images", nargs="+", type=Path, help="image files (any OpenCV format)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="overlay PNG to write")
    parser.add_argument(
        "--backbone", default=Views2DConfig.backbone, choices=("mobilenet_thin", "lightweight_openpose")
    )
    parser.add_argument("--weights", default="", help="checkpoint (needed for lightweight_openpose)")
    parser.add_argument("--width", type=int, default=Views2DConfig.input_width, help="network input width")
    parser.add_argument("--height", type=int, default=Views2DConfig.input_height, help="network input height")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--precision", default="fp32", choices=PRECISIONS)
    parser.add_argument("--threshold", type=float, default=0.3, help="peak threshold")
    parser.add_argument("--panel-width", type=int, default=800, help="pixels per overlay panel")


def run(args: argparse.Namespace) -> int:
    from ..outfiles import SameFileError, refuse_same

    try:
        refuse_same(args.output, [*args.images, args.weights], "output")
    except SameFileError as exc:
        print(f"detect2d: {exc}", file=sys.stderr)
        return 2
    images = []
    for path in args.images:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            print(f"detect2d: {path}: not readable as an image", file=sys.stderr)
            return 2
        images.append(image)
    cfg = Views2DConfig(
        backbone=args.backbone, input_height=args.height, input_width=args.width, weights=args.weights
    )
    from ..model.tfpose_weights import WeightsError

    try:
        views = Views2D(cfg, args.device, args.precision)
    except (ValueError, OSError, WeightsError) as exc:  # missing weights, bad size: rc 2
        print(f"detect2d: {exc}", file=sys.stderr)
        return 2
    panels = []
    for path, image, (heat, paf, a) in zip(args.images, images, views(images)):
        people = group_skeletons_2d(heat, paf, args.threshold)
        necks = len(find_peaks(heat[0], args.threshold))
        print(
            f"{path}: {len(people)} people, {necks} neck peaks > {args.threshold}, max heat {heat.max():.2f}"
        )
        panel = render_overlay(image, heat, paf, a, args.threshold, args.panel_width)
        cv2.putText(panel, path.name, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2)
        panels.append(panel)
    width = max(p.shape[1] for p in panels)
    sheet = np.concatenate([np.pad(p, ((0, 0), (0, width - p.shape[1]), (0, 0))) for p in panels])
    from ..outfiles import atomic_output

    try:
        with atomic_output(args.output) as tmp:
            if not cv2.imwrite(str(tmp), sheet):
                raise OSError("OpenCV could not write it (is the suffix .png or .jpg?)")
    except OSError as exc:
        print(f"detect2d: could not write {args.output}: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.output} ({sheet.shape[1]}x{sheet.shape[0]}), precision {views.precision}")
    return 0
