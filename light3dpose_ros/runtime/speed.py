"""Speed profiles (`estimator.speed`): how much of the CPU one result may cost, chosen by what the
CPU can do (runtime/cpu.py) unless the config names one. docs/performance.md has the tables.

- `full`: the 2D network at 656x368 with all its 6 stages, both networks at `precision` (bf16 on
  AMX). What AMX CPUs and GPUs run (they have the headroom) and the reference of every accuracy
  figure.
- `balanced`: the 2D input sized from the rig (`input_for_rig`: the smallest input whose map
  cells stay well finer than a voxel at the grid centre) and the maps of the 2D network's 3rd
  stage (OpenPose trains every stage to output the maps; stages 4-6 refine them), V2V as in
  `full`. Within the accuracy bands of `full` (eval unchanged: it runs the volumetric half;
  the demo finds the same people); what `auto` picks on CPUs without AMX.
- `fast`: a smaller 2D input from the rig (cells up to 0.75 voxel), the 2D network's 2nd stage
  and the V2V in int8 (OpenVINO, runtime/int8.py). It loses more accuracy in `light3dpose eval`
  than the bands allow: opt-in only.

Settings in the config always win: an input size (`views2d.input_width/input_height` not 0),
`views2d.stages` not 0, an explicit `precision`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from ..config import SPEEDS
from ..letterbox import FULL_INPUT, STRIDE

# 2D inputs tried by `input_for_rig`, smallest first (multiples of 8, about 16:9 like cameras)
INPUT_LADDER: tuple[tuple[int, int], ...] = ((368, 208), (432, 240), (496, 280), (576, 320), FULL_INPUT)
# a map cell's footprint at the grid centre / the voxel size, at most, per profile. Set on the
# Panoptic demo rig (docs/performance.md): 368x208 (8.7 cm cells) put joints 3.0 cm (median)
# from the 656x368 path's, 432x240 (7.5 cm) 2.1 cm; balanced takes the second, fast the first.
CELL_PER_VOXEL = {"balanced": 0.55, "fast": 0.75}


class SpeedError(ValueError):
    """An unknown speed profile or one this backend cannot run."""


@dataclass(frozen=True)
class SpeedPlan:
    """What a speed profile resolved to."""

    name: str  # full | balanced | fast
    why: str  # "auto: ..." or "as configured"
    input_size: tuple[int, int]  # 2D network input (w, h)
    input_why: str  # "as configured", "full profile", "from the rig: ..."
    stages: int  # 2D network stages run (0 = all)
    v2v_precision: str  # "" = the estimator's precision; "int8"


def resolve_speed_name(speed: str, device_type: str) -> tuple[str, str]:
    """(profile, why) for estimator.speed; `auto` = full on CUDA and AMX CPUs, else balanced."""
    from .cpu import cpu_info

    if speed not in SPEEDS:
        raise SpeedError(f"estimator.speed: expected one of {list(SPEEDS)}, got {speed!r}")
    if speed != "auto":
        return speed, "as configured"
    if device_type == "cuda":
        return "full", "auto: CUDA"
    cpu = cpu_info()
    if cpu.isa == "amx":
        return "full", "auto: CPU has AMX bf16"
    return "balanced", f"auto: {cpu.isa} CPU without AMX{' (emulated)' if cpu.emulated else ''}"


def cell_footprint(camera: Any, input_size: tuple[int, int], point: Sequence[float]) -> float:
    """Metres that one map cell of `camera`'s image, letterboxed into `input_size`, spans at
    `point` (world): STRIDE input pixels -> image pixels -> metres at the point's depth."""
    import numpy as np

    scale = min(input_size[0] / camera.width, input_size[1] / camera.height)
    depth = float((camera.R @ np.asarray(point, float) + camera.t)[2])
    focal = float(math.sqrt(camera.K[0, 0] * camera.K[1, 1]))
    if depth <= 0 or focal <= 0:
        return 0.0  # the point is behind this camera: it sets no bound
    return STRIDE / scale * depth / focal


def input_for_rig(
    cameras: Iterable[Any],
    center: Sequence[float],
    voxel_size: float,
    cell_per_voxel: float = CELL_PER_VOXEL["balanced"],
) -> tuple[tuple[int, int], str]:
    """The smallest INPUT_LADDER size whose map cells span at most `cell_per_voxel` voxels at
    the grid centre in every camera (the farthest camera decides); FULL_INPUT without cameras."""
    cams = list(cameras)
    if not cams:
        return FULL_INPUT, "no cameras known yet: the full input"
    limit = cell_per_voxel * voxel_size
    for size in INPUT_LADDER:
        worst = max(cell_footprint(c, size, center) for c in cams)
        if worst <= limit:
            return size, (
                f"from the rig: map cells <= {worst * 100:.1f} cm at the grid centre "
                f"(limit {cell_per_voxel:g} x {voxel_size * 100:.0f} cm voxels)"
            )
    return FULL_INPUT, "from the rig: far cameras need the full input"


PROFILE_STAGES = {"full": 0, "balanced": 3, "fast": 2}


def plan(
    speed: str,
    device_type: str,
    configured_input: tuple[int, int],
    cameras: Iterable[Any],
    center: Sequence[float],
    voxel_size: float,
    configured_stages: int = 0,
) -> SpeedPlan:
    """The SpeedPlan of estimator.speed for this device and rig (see the module docstring)."""
    name, why = resolve_speed_name(speed, device_type)
    if all(configured_input):
        size, input_why = configured_input, "as configured"
    elif any(configured_input):
        raise SpeedError(
            f"views2d.input_width/input_height: set both or neither (0 = from the "
            f"speed profile), got {configured_input[0]}x{configured_input[1]}"
        )
    elif name == "full":
        size, input_why = FULL_INPUT, "full profile"
    else:
        size, input_why = input_for_rig(cameras, center, voxel_size, CELL_PER_VOXEL[name])
    stages = configured_stages or PROFILE_STAGES[name]
    return SpeedPlan(name, why, size, input_why, stages, "int8" if name == "fast" else "")
