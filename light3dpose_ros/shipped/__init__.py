"""The shipped volumetric checkpoint (package data); the Estimator loads it (estimator.load_model).

`volumetric_cpu32.pt` is V2V32 on paf3d features for the CPU default grid (32 x 32 x 16 voxels of
15 cm), trained on synthetic scenes by the command in docs/training.md. The file carries its
config (model.volumetric.save_checkpoint), so loading needs nothing else.
"""

from __future__ import annotations

from pathlib import Path

SHIPPED_DIR = Path(__file__).resolve().parent
SHIPPED_MODEL = "volumetric_cpu32.pt"


def shipped_model_path() -> Path:
    """Path of the shipped checkpoint; FileNotFoundError naming the folder when it is absent."""
    path = SHIPPED_DIR / SHIPPED_MODEL
    if not path.is_file():
        raise FileNotFoundError(
            f"no shipped volumetric model: {path} is missing (train one with "
            "`light3dpose train`, see docs/training.md)"
        )
    return path
