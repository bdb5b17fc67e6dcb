"""The voxel cube C placed in the world: Qx x Qy x Qz voxels of edge `voxel_size` (metres, z up).

Voxel (ix, iy, iz) has its centre at `origin + (ix, iy, iz) * voxel_size`; `origin` is the centre
of voxel (0, 0, 0) and `center` the centre of the whole cube. Axis order is (x, y, z) everywhere:
volumes are (..., Qx, Qy, Qz).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from ..calib.rig import check_space_center, check_space_size
from ..config import GridConfig


@dataclass(frozen=True)
class VoxelGrid:
    """A regular voxel grid: shape (Qx, Qy, Qz), edge `voxel_size`, cube centre `center`."""

    shape: tuple[int, int, int]
    voxel_size: float
    center: tuple[float, float, float]

    def __post_init__(self) -> None:
        shape = tuple(int(s) for s in self.shape)
        if len(shape) != 3 or min(shape) < 1:
            raise ValueError(f"VoxelGrid: shape must be 3 positive ints, got {self.shape!r}")
        if not float(self.voxel_size) > 0:
            raise ValueError(f"VoxelGrid: voxel_size must be > 0, got {self.voxel_size!r}")
        center = tuple(float(c) for c in self.center)
        if len(center) != 3:
            raise ValueError(f"VoxelGrid: center must be 3 numbers, got {self.center!r}")
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "voxel_size", float(self.voxel_size))
        object.__setattr__(self, "center", center)

    @classmethod
    def from_config(cls, cfg: GridConfig) -> VoxelGrid:
        return cls(tuple(cfg.shape), cfg.voxel_size, tuple(cfg.center))  # type: ignore[arg-type]

    def to_config(self) -> GridConfig:
        return GridConfig(self.shape, self.voxel_size, self.center)

    def with_center(self, center: tuple[float, float, float]) -> VoxelGrid:
        return VoxelGrid(self.shape, self.voxel_size, center)

    @property
    def num_voxels(self) -> int:
        return int(np.prod(self.shape))

    @property
    def origin(self) -> np.ndarray:
        """World position (3,) of the centre of voxel (0, 0, 0)."""
        half = (np.asarray(self.shape, dtype=np.float64) - 1.0) / 2.0
        return np.asarray(self.center, dtype=np.float64) - half * self.voxel_size

    @property
    def extent(self) -> tuple[np.ndarray, np.ndarray]:
        """(min corner, max corner) of the cube in world metres (voxel faces, not centres)."""
        lo = self.origin - 0.5 * self.voxel_size
        return lo, lo + np.asarray(self.shape) * self.voxel_size

    def index_to_world(self, idx: Any) -> Any:
        """Float voxel indices (..., 3) -> world points (..., 3). numpy in, numpy out; torch in,
        torch out (same dtype/device)."""
        if isinstance(idx, torch.Tensor):
            origin = torch.as_tensor(self.origin, dtype=idx.dtype, device=idx.device)
            return origin + idx * self.voxel_size
        return self.origin + np.asarray(idx, dtype=np.float64) * self.voxel_size

    def world_to_index(self, points: Any) -> Any:
        """World points (..., 3) -> float voxel indices (..., 3) (voxel centres at integers)."""
        if isinstance(points, torch.Tensor):
            origin = torch.as_tensor(self.origin, dtype=points.dtype, device=points.device)
            return (points - origin) / self.voxel_size
        return (np.asarray(points, dtype=np.float64) - self.origin) / self.voxel_size

    def centers(self, device: Any = None, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """World positions of all voxel centres, (Qx, Qy, Qz, 3)."""
        axes = [torch.arange(n, dtype=torch.float64, device=device) for n in self.shape]
        idx = torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1)
        return self.index_to_world(idx).to(dtype)


CPU_GRID = VoxelGrid((32, 32, 16), 0.15, (0.0, 0.0, 1.2))
"""The CPU default: 4.8 x 4.8 x 2.4 m at 15 cm."""
PAPER_GRID = VoxelGrid((64, 64, 32), 0.075, (0.0, 0.0, 1.2))
"""The paper's quantization: 64 x 64 x 32 voxels of 7.5 cm (4.8 x 4.8 x 2.4 m)."""


MAX_VOXELS = 1 << 26
"""Voxels of one grid (67 M, some GB of features): beyond that no machine runs the network."""


def grid_for_space(
    grid: GridConfig,
    space: Any = None,
    center: Sequence[float] | None = None,
    size: Sequence[float] | None = None,
    step: int = 4,
) -> GridConfig:
    """`grid` placed on a detection space (a calibration's `Space` or None): centred on `center`,
    else the space's centre, else its own; where a size is known (`size`, else the space's) its
    shape becomes the voxels of `grid.voxel_size` covering it, rounded up to a multiple of `step`
    (the model's divisor, `VolumetricConfig.grid_divisor`: 4 for V2V's two poolings), else it
    keeps its shape. The one rule of the nodes, replay and lift (through `Estimator(...,
    space=...)`); ValueError for a centre or sizes out of range."""
    center = center or (space.center if space is not None else grid.center)
    size = size or (space.size if space is not None else None)
    check_space_center(center)
    if size is not None:
        check_space_size(size)
    shape = grid.shape
    if size is not None:
        nx, ny, nz = (int(step * np.ceil(x / grid.voxel_size / step)) for x in size)
        shape = (nx, ny, nz)
    if math.prod(shape) > MAX_VOXELS:
        raise ValueError(
            f"space size {list(size or [])} m at {grid.voxel_size} m voxels needs "
            f"a grid of {shape} = {math.prod(shape):,} voxels, more than "
            f"{MAX_VOXELS:,}: a smaller space or larger voxels"
        )
    return replace(grid, shape=shape, center=tuple(center))
