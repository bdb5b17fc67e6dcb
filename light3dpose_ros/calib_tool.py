"""`light3dpose convert-calib IN -o OUT.yaml`: any calibration format we read -> our YAML."""
from __future__ import annotations

import argparse

from .geometry import load_calibration, save_calibration


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", help="calibration file (our YAML, Panoptic JSON, VoxelPose JSON)")
    parser.add_argument("-o", "--output", required=True, help="output YAML (our schema)")
    parser.add_argument("--cameras", nargs="*", default=None, help="keep only these cameras")


def run(args: argparse.Namespace) -> int:
    calib = load_calibration(args.input)
    if args.cameras:
        calib = calib.subset(args.cameras)
    save_calibration(calib, args.output)
    print(f"wrote {len(calib.cameras)} cameras to {args.output}")
    return 0
