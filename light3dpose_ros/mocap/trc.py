"""OpenSim's TRC marker files: one marker per CMU14 joint, one row per synchronized set.

The layout OpenSim's `TRCFileAdapter` reads: a `PathFileType 4 (X/Y/Z)` line, the header
(DataRate, CameraRate, NumFrames, NumMarkers, Units, OrigDataRate, OrigDataStartFrame,
OrigNumFrames), the marker names (each over its X/Y/Z columns), the `X1 Y1 Z1 ...` line, a blank
line, then `Frame#  Time  x y z ...` rows, tab-separated. A missing joint (or a person absent
from a set) is three empty fields, which OpenSim reads as NaN.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..layout import CMU14_JOINTS
from ..outfiles import atomic_output
from .series import convert


def trc_text(
    name: str,
    times_s: Sequence[float],
    joints: np.ndarray,
    rate: float,
    units: str = "m",
    axes: str = "opensim",
    markers: Sequence[str] = CMU14_JOINTS,
) -> str:
    """The TRC file of one person: `joints` (frames, markers, 3) world metres, NaN = missing."""
    xyz = convert(joints, units, axes)
    n, m = len(times_s), len(markers)
    if xyz.shape != (n, m, 3):
        raise ValueError(f"TRC {name}: joints {xyz.shape} do not match {n} frames x {m} markers")
    digits = 6 if units == "m" else 3
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{rate:.6g}\t{rate:.6g}\t{n}\t{m}\t{units}\t{rate:.6g}\t1\t{n}",
        "Frame#\tTime\t" + "\t".join(f"{k}\t\t" for k in markers).rstrip("\t"),
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, m + 1)),
        "",
    ]
    for f, (t, row) in enumerate(zip(times_s, xyz), start=1):
        cells = ["" if not np.isfinite(v) else f"{v:.{digits}f}" for v in row.ravel()]
        lines.append(f"{f}\t{t:.6f}\t" + "\t".join(cells))
    return "\n".join(lines) + "\n"


def write_trc(
    path: str | Path,
    times_s: Sequence[float],
    joints: np.ndarray,
    rate: float,
    units: str = "m",
    axes: str = "opensim",
) -> Path:
    """Write one person's TRC atomically (see `trc_text`)."""
    path = Path(path)
    text = trc_text(path.name, times_s, joints, rate, units, axes)
    with atomic_output(path) as tmp:
        tmp.write_text(text)
    return path
