"""Extrinsics refined from people walking in the rig (see run_people)."""
from __future__ import annotations

import argparse


def run_people(args: argparse.Namespace) -> int:
    raise ValueError("calibrate people: not yet available")
