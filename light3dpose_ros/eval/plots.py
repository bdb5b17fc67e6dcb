"""The benchmark figures, drawn with matplotlib's Agg canvas (no display) and written atomically.

`views_figure` is accuracy against the number of views (`light3dpose eval`); `tracking_figure`
shows the tracking benchmark (`light3dpose eval --tracking`) from `TrackingPanel`s that
eval_tracking computes. Both take results only, so a figure can be redrawn from saved numbers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..layout import person_color
from ..outfiles import atomic_output

DPI = 100
VIEWS_SIZE = (9.0, 3.8)  # inches: 900 x 380 pixels at DPI
CURVE_COLORS = ("tab:blue", "tab:green", "tab:red", "tab:purple")
GT_GREY = "0.75"


def save_png(fig: Figure, path: str | Path) -> Path:
    """Write `fig` as PNG to `path` through a temporary file beside it (outfiles.atomic_output:
    readers never see half a file; a failed write leaves an older file as it was)."""
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        FigureCanvasAgg(fig).print_png(f)
    return Path(path)


# -- accuracy against views -------------------------------------------------------------------


def views_figure(curves: Mapping[str, Mapping[int, Mapping[str, Any]]]) -> Figure:
    """PCP (%) and MPJPE (cm) against the number of views, one line per benchmark.

    curves: name -> views -> metrics (`pcp` 0..1, `mpjpe` metres; as `eval --json` writes them).
    Views are spaced evenly (1 2 3 4 5 10); a NaN (nobody matched) is left out of its line;
    curves named "... oracle" are dashed."""
    fig = Figure(figsize=VIEWS_SIZE, dpi=DPI, layout="constrained")
    all_v = sorted({int(v) for c in curves.values() for v in c})
    pos = {v: i for i, v in enumerate(all_v)}
    axes = fig.subplots(1, 2)
    panels = ((axes[0], "PCP (%)", "pcp"), (axes[1], "MPJPE (cm)", "mpjpe"))
    for ax, title, key in panels:
        for k, (name, c) in enumerate(curves.items()):
            pts = [(pos[int(v)], 100 * float(r[key])) for v, r in c.items() if np.isfinite(float(r[key]))]
            if not pts:
                continue
            x, y = zip(*pts)
            ax.plot(
                x,
                y,
                marker="o",
                markersize=5,
                linewidth=2,
                label=name,
                clip_on=False,
                color=CURVE_COLORS[k % len(CURVE_COLORS)],
                linestyle="--" if name.endswith("oracle") else "-",
            )
        ax.set_title(title, loc="left")
        ax.set_xticks(range(len(all_v)), [str(v) for v in all_v])
        ax.set_xlabel("views")
        ax.grid(axis="y", color="0.9")
        if key == "pcp":
            ax.set_ylim(0, 100)
        else:
            ax.set_ylim(bottom=0)
    axes[0].legend(loc="lower right", fontsize="small", frameon=False)
    return fig


def write_views_plot(path: str | Path, curves: Mapping[str, Mapping[int, Mapping[str, Any]]]) -> Path:
    """`views_figure(curves)` as a PNG at `path`."""
    return save_png(views_figure(curves), path)


# -- tracking ---------------------------------------------------------------------------------


@dataclass
class ErrorTrace:
    """One joint's error (output - GT along the walk, metres) of one GT person, per frame of
    one track (NaN = not matched to that track)."""

    track_id: int
    raw: np.ndarray  # (F,) smoothing off
    smoothed: np.ndarray  # (F,) smoothing on


@dataclass
class TrackingPanel:
    """One sequence of the tracking figure, already computed."""

    title: str  # e.g. "walk: IDSW 0"
    gt_paths: np.ndarray  # (P, T, 2) GT neck xy per person
    necks: dict[int, np.ndarray]  # track id -> (N, 2) output neck xy
    errors: dict[str, ErrorTrace | None] = field(default_factory=dict)  # joint label -> trace


def tracking_figure(
    panels: Sequence[TrackingPanel], space_half: float, margin: float = 1.5, span: float = 0.15
) -> Figure:
    """A column per sequence: top view of the output necks coloured by track id over the grey
    GT paths (the square: the space +- `space_half`), then one row per traced joint: its error
    within +- `span` metres, raw grey, smoothed in the track's colour."""
    labels = list(panels[0].errors) if panels else []
    rows = 1 + len(labels)
    fig = Figure(figsize=(3.1 * max(len(panels), 1), 3.0 * rows + 1.0), dpi=DPI, layout="constrained")
    axes = np.asarray(fig.subplots(rows, max(len(panels), 1), squeeze=False))
    lim = space_half + margin
    for c, panel in enumerate(panels):
        top = axes[0, c]
        for path in panel.gt_paths:
            top.plot(path[:, 0], path[:, 1], color=GT_GREY, linewidth=2.5, solid_capstyle="round", zorder=1)
        for track_id, xy in panel.necks.items():
            top.scatter(xy[:, 0], xy[:, 1], s=5, color=person_color(track_id), linewidths=0, zorder=2)
        top.add_patch(_square(space_half))
        top.set(xlim=(-lim, lim), ylim=(-lim, lim), aspect="equal", xticks=[], yticks=[])
        top.set_title(panel.title, loc="left", fontsize="medium")
        for r, label in enumerate(labels, start=1):
            ax = axes[r, c]
            ax.axhline(0.0, color="black", linewidth=0.8)
            ax.set(ylim=(-100 * span, 100 * span), xticks=[])
            ax.set_title(f"{label} error", loc="right", fontsize="small")
            if c == 0:
                ax.set_ylabel("cm")
            trace = panel.errors.get(label)
            if trace is None:
                continue
            ax.plot(100 * trace.raw, color="0.65", linewidth=1)
            ax.plot(100 * trace.smoothed, color=person_color(trace.track_id), linewidth=2)
    fig.suptitle(
        "row 1: neck xy per track id (grey: GT paths); below: error along the walk "
        "(output - GT) of GT person 0, raw grey, smoothed in the track colour",
        fontsize="small",
    )
    return fig


def write_tracking_plot(path: str | Path, panels: Sequence[TrackingPanel], space_half: float) -> Path:
    """`tracking_figure(panels, space_half)` as a PNG at `path`."""
    return save_png(tracking_figure(panels, space_half), path)


def _square(half: float) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle((-half, -half), 2 * half, 2 * half, fill=False, edgecolor="0.85")
