"""`light3dpose convert-calib IN -o OUT.yaml`: any calibration format we read -> our YAML."""

from __future__ import annotations

import argparse
import sys

from ..calib.load import load_calibration
from ..calib.ours import save_calibration
from ..calib.rig import CalibrationError
from ..calib.world import UNITS
from ..outfiles import SameFileError, refuse_same


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "input",
        help="calibration: our YAML, Panoptic JSON, VoxelPose JSON, "
        "EasyMocap intri.yml/extri.yml (or their folder), Pose2Sim / anipose / "
        "caliscope Calib.toml",
    )
    parser.add_argument("-o", "--output", required=True, help="output YAML (our schema)")
    parser.add_argument("--cameras", nargs="*", default=None, help="keep only these cameras")
    parser.add_argument(
        "--units",
        choices=sorted(UNITS),
        default=None,
        help="unit of the input's translations (EasyMocap / Calib.toml; "
        "default m; anipose writes its board's unit, often mm)",
    )
    parser.add_argument(
        "--up",
        default=None,
        help="the input world's up direction (+x -x +y -y +z -z or 'X,Y,Z'), "
        "rotated onto our +z; -y for anipose's camera-0 world with a level "
        "camera 0. Without it the input must already be z up",
    )


def run(args: argparse.Namespace) -> int:
    try:
        refuse_same(args.output, [args.input])
        calib = load_calibration(args.input, units=args.units, up=args.up)
        if args.cameras:
            calib = calib.subset(args.cameras)
    except (CalibrationError, SameFileError) as exc:
        print(f"convert-calib: {exc}", file=sys.stderr)
        return 2
    save_calibration(calib, args.output)
    print(f"wrote {len(calib.cameras)} cameras to {args.output}")
    return 0
