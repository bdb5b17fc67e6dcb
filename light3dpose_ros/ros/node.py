"""`light3dpose node`: the ROS 2 node (all cameras in one process). Work in progress."""
from __future__ import annotations

import argparse

ACCEPTS_ROS_ARGS = True


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--params-file", default="",
                        help="node parameters YAML (default: the shipped config/node.yaml)")


def run(args: argparse.Namespace) -> int:
    raise SystemExit("light3dpose node: not implemented yet")
