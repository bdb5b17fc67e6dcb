"""Shared test fixtures: paths to the real data beside the project."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
DEMO = SHARED_DATA / "panoptic_demo"
DEMO_CAMERAS = ("00_03", "00_06", "00_12", "00_13", "00_23")


@pytest.fixture(scope="session")
def demo_dir() -> Path:
    if not DEMO.is_dir():
        pytest.skip(f"real demo data not found at {DEMO}")
    return DEMO
