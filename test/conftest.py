"""Shared test fixtures: paths to the real data beside the project."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
DEMO = SHARED_DATA / "panoptic_demo"
DEMO_CAMERAS = ("00_03", "00_06", "00_12", "00_13", "00_23")


def shipped_model() -> Path | None:
    """The shipped volumetric model, or None while there is none (tests then run the untrained
    "identity" vote or skip)."""
    from light3dpose_ros.estimator import EstimatorError, shipped_model_path
    try:
        return shipped_model_path()
    except EstimatorError:
        return None


@pytest.fixture(scope="session")
def demo_dir() -> Path:
    if not DEMO.is_dir():
        pytest.skip(f"real demo data not found at {DEMO}")
    return DEMO
