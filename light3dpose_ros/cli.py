"""`light3dpose`: one command line with a subcommand for every job.

Each subcommand lives in the module that does the work; that module provides
`add_arguments(parser)` and `run(args) -> int`. Modules are imported only when their command
runs, so `light3dpose --help` stays fast and needs neither torch nor rclpy.

No traceback reaches a user: an error that escapes a command becomes one line on stderr,
rc 2 for bad input or usage (the package's error classes, ValueError, OSError) and 1 for
anything else; Ctrl-C gives rc 130, SIGTERM (`timeout`, systemd, docker) the same cleanup and
rc 143 (interrupts.py; the ROS nodes leave SIGTERM to rclpy). `--debug` (anywhere before `--ros-args`) or
LIGHT3DPOSE_DEBUG=1 shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from .interrupts import handle_sigterm, restore_sigterm, stop_rc, stop_words
from .outfiles import remove_leftovers

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "node": ("light3dpose_ros.ros.node", "run the ROS 2 node (all cameras in one process)"),
    "view_node": ("light3dpose_ros.ros.view_node", "ROS 2 node: one camera's 2D stage -> compact maps"),
    "fusion_node": ("light3dpose_ros.ros.fusion_node", "ROS 2 node: view maps of N cameras -> 3D skeletons"),
    "replay": ("light3dpose_ros.bags.replay", "run a recorded bag offline, write results to MCAP + PNG"),
    "video": ("light3dpose_ros.standalone.video", "synchronized videos -> MCAP, JSONL, TRC, C3D (no ROS)"),
    "live": ("light3dpose_ros.standalone.live", "cameras or streams grabbed live, Foxglove view (no ROS)"),
    "play": ("light3dpose_ros.bags.play", "publish a bag into the live ROS graph with its timing"),
    "make-bag": ("light3dpose_ros.bags.make_bag", "build a bag from per-camera image folders"),
    "detect2d": ("light3dpose_ros.tools.detect2d", "2D heatmap/PAF overlay of images, for a quick look"),
    "lift": ("light3dpose_ros.tools.lift", "3D skeletons from any 2D detector's keypoints (JSONL)"),
    "train": ("light3dpose_ros.train", "train the volumetric network on synthetic scenes"),
    "eval": ("light3dpose_ros.eval.views", "evaluate the model: synthetic benchmark, Panoptic GT, tracking"),
    "export": ("light3dpose_ros.tools.export", "write the 2D and volumetric networks as ONNX"),
    "bench": ("light3dpose_ros.tools.bench", "speed benchmarks (prints tables)"),
    "setup-weights": ("light3dpose_ros.tools.setup_weights", "fetch + convert the pretrained 2D weights"),
    "convert-calib": ("light3dpose_ros.tools.convert_calib", "convert a calibration file to our YAML"),
    "calibrate": (
        "light3dpose_ros.calibrate.command",
        "calibrate a rig: from a ChArUco board or chessboard, or refine it from people",
    ),
}
ROS_NODES = frozenset({"node", "view_node", "fusion_node"})


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="light3dpose", description="Multi-person 3D pose estimation from calibrated multi-camera rigs."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


DEBUG_ENV = "LIGHT3DPOSE_DEBUG"
INPUT_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, LookupError)
"""Bad input or usage (rc 2): every package error class derives from ValueError, or is one of
the bag errors added in `_input_errors`."""


def _input_errors() -> tuple[type[BaseException], ...]:
    extra: list[type[BaseException]] = []
    for module, name in (
        ("light3dpose_ros.bags.reader", "BagError"),
        ("light3dpose_ros.bags.writer", "BagWriteError"),
        ("light3dpose_ros.ros.node", "NodeSetupError"),
        ("light3dpose_ros.model.tfpose_weights", "WeightsError"),
    ):
        mod = sys.modules.get(module)  # only what the command imported: no import cost here
        if mod is not None and hasattr(mod, name):
            extra.append(getattr(mod, name))
    return INPUT_ERRORS + tuple(extra)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    if not isinstance(exc, _input_errors()) or isinstance(exc, (KeyError, IndexError)):
        text = f"{type(exc).__name__}: {text}"
    return text


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    end = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    debug = "--debug" in argv[:end] or os.environ.get(DEBUG_ENV, "") not in ("", "0")
    argv = [a for i, a in enumerate(argv) if not (i < end and a == "--debug")]
    name = argv[0] if argv and argv[0] in COMMANDS else ""
    # rclpy handles SIGTERM in the nodes (ros/common.spin)
    previous = handle_sigterm() if name not in ROS_NODES else None
    try:
        return _main(argv)
    except KeyboardInterrupt as exc:
        remove_leftovers()
        if debug:
            raise
        print(f"light3dpose {name}: {stop_words(exc)}".replace("  ", " "), file=sys.stderr)
        return stop_rc(exc)
    except Exception as exc:  # the one place an unexpected error becomes a line, not a traceback
        remove_leftovers()
        if debug:
            raise
        rc = 2 if isinstance(exc, _input_errors()) else 1
        hint = "" if rc == 2 else f" (--debug or {DEBUG_ENV}=1 shows the traceback)"
        print(f"light3dpose {name}: error: {_one_line(exc)}{hint}".replace("  ", " "), file=sys.stderr)
        return rc
    finally:
        restore_sigterm(previous)


def _main(argv: list[str]) -> int:
    # torch's OpenMP threads spin-wait by default, which loses badly beside ROS executor threads
    # and other busy processes (docs/performance.md, "Timing on a loaded CPU"). Set before torch
    # is imported; the user's value wins.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    if not argv or argv[0] not in COMMANDS:
        parser = build_parser()
        if not argv or argv[0] in ("-h", "--help"):
            parser.print_help()
            return 0 if argv else 2
        parser.error(f"unknown command {argv[0]!r}; choose from {', '.join(COMMANDS)}")
    name, rest = argv[0], argv[1:]
    module_name, help_text = COMMANDS[name]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog=f"light3dpose {name}", description=help_text)
    module.add_arguments(parser)
    parser.add_argument(
        "--debug",
        action="store_true",
        default=False,
        help=f"show the traceback of an error (or {DEBUG_ENV}=1)",
    )
    if getattr(module, "ACCEPTS_ROS_ARGS", False):  # ROS nodes take --ros-args ... verbatim
        args, ros_args = parser.parse_known_args(rest)
        args.ros_args = ros_args
    else:
        args = parser.parse_args(rest)
    return int(module.run(args) or 0)


def node_main() -> int:
    """Entry point `lib/light3dpose/node` (what `ros2 run light3dpose node` starts)."""
    return main(["node", *sys.argv[1:]])


def view_node_main() -> int:
    return main(["view_node", *sys.argv[1:]])


def fusion_node_main() -> int:
    return main(["fusion_node", *sys.argv[1:]])


if __name__ == "__main__":
    sys.exit(main())
