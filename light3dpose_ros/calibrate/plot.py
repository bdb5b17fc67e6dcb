"""The rig as a PNG: a top view (x, y) and a side view (x, z) of the camera frusta with their
names, the board poses and the world axes (matplotlib's Agg canvas, as eval/plots.py)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..eval.plots import save_png
from ..geometry import Camera

FRUSTUM_DEPTH = 0.4  # metres drawn of each camera's view pyramid
CAMERA_COLOR = "tab:blue"
BOARD_COLOR = "tab:orange"


def frustum(cam: Camera, depth: float = FRUSTUM_DEPTH) -> np.ndarray:
    """World points (5, 3): the centre, then the image corners at `depth` in front."""
    corners = np.array([[0, 0], [cam.width, 0], [cam.width, cam.height], [0, cam.height]], float)
    rays = np.linalg.solve(cam.K, np.c_[corners, np.ones(4)].T).T * depth
    return np.vstack([cam.center, (rays - cam.t) @ cam.R])


def rig_figure(cameras: Sequence[Camera], boards: Sequence[np.ndarray] = (), title: str = "") -> Figure:
    """boards: (4, 3) world outlines of the board poses."""
    fig = Figure(figsize=(12.0, 5.6), dpi=100)
    for k, (axes, name) in enumerate((((0, 1), "top view (x, y)"), ((0, 2), "side view (x, z)"))):
        ax = fig.add_subplot(1, 2, k + 1)
        i, j = axes
        for outline in boards:
            ring = np.vstack([outline, outline[:1]])
            ax.plot(ring[:, i], ring[:, j], color=BOARD_COLOR, lw=0.6, alpha=0.5)
        for cam in cameras:
            f = frustum(cam)
            for c in range(1, 5):
                ax.plot(f[[0, c], i], f[[0, c], j], color=CAMERA_COLOR, lw=0.8)
            ring = f[[1, 2, 3, 4, 1]]
            ax.plot(ring[:, i], ring[:, j], color=CAMERA_COLOR, lw=0.8)
            ax.plot(*f[0, [i, j]], "o", color=CAMERA_COLOR, ms=3)
            ax.annotate(
                cam.name,
                (float(f[0, i]), float(f[0, j])),
                textcoords="offset points",
                xytext=(4, 4),
                fontsize=8,
            )
        for axis, color in ((0, "red"), (1, "green"), (2, "blue")):
            end = np.zeros(3)
            end[axis] = 0.5
            ax.plot([0, end[i]], [0, end[j]], color=color, lw=2)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, lw=0.3)
        ax.set_xlabel("xyz"[i] + " (m)")
        ax.set_ylabel("xyz"[j] + " (m)")
        ax.set_title(name, fontsize=10)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def write_rig_png(
    path: str | Path, cameras: Sequence[Camera], boards: Sequence[np.ndarray] = (), title: str = ""
) -> Path:
    return save_png(rig_figure(cameras, boards, title), path)
