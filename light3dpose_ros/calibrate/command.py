"""`light3dpose calibrate board | print-board | people`: calibrate a rig.

    light3dpose calibrate print-board -o board.pdf [board options] [--dpi 300]
    light3dpose calibrate board (--images DIR | --bag BAG) -o rig.yaml [board options]
        [--intrinsics FILE ...] [--refine-intrinsics] [--world-frame N] [--world-height H]
        [--png rig.png]
    light3dpose calibrate people --cameras RIG.yaml --detections IN.jsonl -o OUT.yaml
        [--fix CAM] [--height METRES]

Board options: --board charuco --squares 7x5 --square-size 0.08 --marker-size 0.06
--dictionary DICT_5X5_100 (metres; any OpenCV predefined dictionary), or --board chessboard
--squares 9x6 --square-size 0.04 (squares, not inner corners). See README "Calibrate your rig".
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from ..geometry import Camera
from ..outfiles import refuse_same
from .board import Board, Detection, parse_squares

PRINT_DPI = 300


def _board_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("board")
    g.add_argument("--board", choices=("charuco", "chessboard"), default="charuco")
    g.add_argument("--squares", default="7x5", help="squares along x and y (default 7x5)")
    g.add_argument("--square-size", type=float, default=0.08, help="metres (default 0.08)")
    g.add_argument(
        "--marker-size", type=float, default=0.06, help="ChArUco marker side in metres (default 0.06)"
    )
    g.add_argument(
        "--dictionary",
        default="DICT_5X5_100",
        help="ChArUco: OpenCV predefined dictionary (default DICT_5X5_100)",
    )
    g.add_argument(
        "--legacy-pattern",
        action="store_true",
        help="ChArUco boards of OpenCV < 4.6 (their layout differs for an even number of rows)",
    )


def _board(args: argparse.Namespace) -> Board:
    return Board(
        args.board,
        parse_squares(args.squares),
        args.square_size,
        args.marker_size,
        args.dictionary,
        args.legacy_pattern,
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = sub.add_parser(
        "board",
        help="a rig from views of a ChArUco board or chessboard",
        description="Intrinsics, extrinsics and world frame from board views.",
    )
    src = b.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--images",
        help="one folder per camera: <cam>/<cam>_<frame>.png, the same "
        "frame number = the same instant (make-bag's layout)",
    )
    src.add_argument(
        "--bag",
        help="a rosbag2 bag (.db3 or MCAP): every image topic is a camera; instants from our synchronizer",
    )
    b.add_argument("-o", "--output", required=True, help="calibration YAML to write (our schema)")
    b.add_argument("--cameras", nargs="+", default=None, help="only these cameras")
    _board_options(b)
    b.add_argument(
        "--intrinsics",
        nargs="+",
        default=None,
        metavar="FILE",
        help="keep these intrinsics: our calibration YAML, or ROS camera_calibration "
        "YAMLs (one per camera, its camera_name or file name = the camera)",
    )
    b.add_argument(
        "--refine-intrinsics",
        action="store_true",
        help="refine the given --intrinsics in the bundle adjustment too (computed ones always are)",
    )
    b.add_argument(
        "--free-k3",
        action="store_true",
        help="estimate k3 as well (default 0, as ROS camera_calibration: a free k3 "
        "trades off against the focal length unless views reach the image corners)",
    )
    b.add_argument(
        "--world-frame",
        default=None,
        metavar="N",
        help="the frame whose board defines the world (default: the one seen by the "
        "most cameras; with --bag the N-th synchronized set, from 0): origin at its "
        "first inner corner, x along its squares' first axis, z out of its printed "
        "face (a board face up on the floor: z up)",
    )
    b.add_argument(
        "--world-height",
        type=float,
        default=0.0,
        metavar="H",
        help="the board's height above the floor in metres (a board on a table: the "
        "world origin goes H below it)",
    )
    b.add_argument("--png", default=None, help="write a PNG of the rig (top and side view)")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")

    pb = sub.add_parser(
        "print-board",
        help="write the board as a PNG or PDF at its true size",
        description="The board to print, at its true size (print at 100 %%, "
        "no 'fit to page'); the margin names its settings.",
    )
    pb.add_argument("-o", "--output", required=True, help=".png or .pdf")
    _board_options(pb)
    pb.add_argument("--dpi", type=int, default=PRINT_DPI, help=f"default {PRINT_DPI}")
    pb.add_argument("--margin", type=float, default=None, help="white margin in metres (default: one square)")

    pp = sub.add_parser(
        "people",
        help="refine a rig's extrinsics from people walking in it",
        description="Refine the extrinsics of a rig from 2D detections of the "
        "people walking in it (no board).",
    )
    pp.add_argument(
        "--cameras",
        required=True,
        help="the rig: trusted intrinsics, approximate "
        "extrinsics (our YAML or any format --calibration reads)",
    )
    srcp = pp.add_mutually_exclusive_group(required=True)
    srcp.add_argument("--detections", help="2D keypoints, JSONL (lift's input format)")
    srcp.add_argument("--bag", help="a bag: runs our 2D stage on its images")
    pp.add_argument("-o", "--output", required=True, help="calibration YAML to write")
    pp.add_argument("--fix", default=None, help="the camera held fixed (default: the first)")
    pp.add_argument(
        "--height",
        type=float,
        default=None,
        metavar="METRES",
        help="scale from the people's median standing height (default: keep the input rig's scale)",
    )
    pp.add_argument(
        "--min-score",
        type=float,
        default=0.05,
        help="keypoints with a lower score are missing (default 0.05)",
    )
    pp.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.action == "print-board":
        return _print_board(args)
    if args.action == "board":
        return _calibrate_board(args)
    from .people import run_people

    return run_people(args)


# --- print-board --------------------------------------------------------------------------------


def _print_board(args: argparse.Namespace) -> int:
    import cv2

    board = _board(args)
    out = Path(args.output)
    if out.suffix.lower() not in (".png", ".pdf"):
        raise ValueError(f"-o {out}: expected a .png or .pdf file name")
    if not 50 <= args.dpi <= 2400:
        raise ValueError(f"--dpi: expected 50..2400, got {args.dpi}")
    margin = board.square_size if args.margin is None else args.margin
    if not 0 <= margin < 1:
        raise ValueError(f"--margin: expected metres in [0, 1), got {margin}")
    pps = int(round(board.square_size / 0.0254 * args.dpi))
    if pps < 20:
        raise ValueError(
            f"--dpi {args.dpi}: a {board.square_size * 1000:g} mm square would be {pps} px; raise --dpi"
        )
    px_per_m = pps / board.square_size  # exact squares: the file's resolution follows them
    dpi = px_per_m * 0.0254
    m = int(round(margin * px_per_m))
    img = cv2.copyMakeBorder(board.image(pps), m, m, m, m, cv2.BORDER_CONSTANT, value=255)
    caption = (
        f"{board.describe()}   square {board.square_size * 1000:g} mm: check with a ruler (print at 100 %)"
    )
    scale = min(m * 0.35, 60) / 22.0
    if scale > 0.15:
        cv2.putText(
            img,
            caption,
            (m, img.shape[0] - m // 3),
            cv2.FONT_HERSHEY_SIMPLEX,
            scale,
            128,
            max(1, int(scale * 1.5)),
            cv2.LINE_AA,
        )
    from PIL import Image

    from ..outfiles import atomic_output

    h, w = img.shape
    with atomic_output(out) as tmp:  # PIL writes the resolution: the file knows its size
        Image.fromarray(img).save(tmp, format=out.suffix[1:].upper(), dpi=(dpi, dpi), resolution=dpi)
    print(
        f"wrote {out}: {w / px_per_m * 1000:.0f} x {h / px_per_m * 1000:.0f} mm at "
        f"{dpi:.2f} dpi "
        f"({board.describe()}); print at 100 % and measure a square"
    )
    return 0


# --- board --------------------------------------------------------------------------------------


def _load_intrinsics(files: list[str], cameras: list[str]) -> dict[str, Camera]:
    """Intrinsics by camera from our YAML (or any calibration) or ROS camera_info YAMLs."""
    import yaml

    from ..calib.camera_info import is_camera_info_yaml, load_camera_info_yaml
    from ..calib.load import load_calibration
    from ..calib.rig import CalibrationError
    from ..textfiles import load_yaml_unique

    out: dict[str, Camera] = {}
    for f in files:
        path = Path(f)
        data: Any = None
        if path.suffix.lower() in (".yaml", ".yml") and path.is_file():
            try:
                data = load_yaml_unique(path.read_text())
            except yaml.YAMLError:
                data = None
        if is_camera_info_yaml(data):
            name = str(data.get("camera_name") or path.stem)
            if name not in cameras and path.stem in cameras:
                name = path.stem
            if name not in cameras:
                raise CalibrationError(
                    f"{path}: camera {name!r} (camera_name, or the file name) "
                    f"is none of the cameras {cameras}"
                )
            e = load_camera_info_yaml(path, name)
            out[name] = Camera(
                name,
                np.asarray(e["K"], float).reshape(3, 3),
                np.asarray(e["dist"], float),
                np.eye(3),
                np.zeros(3),
                e["width"],
                e["height"],
            )
        else:
            calib = load_calibration(path)
            out.update({n: c for n, c in calib.cameras.items() if n in cameras})
    return out


def _calibrate_board(args: argparse.Namespace) -> int:
    from ..calib.ours import save_calibration
    from .rig import Views, calibrate_rig, format_report
    from .sources import scan_bag, scan_folders

    board = _board(args)
    inputs = [p for p in (args.images, args.bag, *(args.intrinsics or [])) if p]
    refuse_same(args.output, inputs, "-o")
    if args.png:
        refuse_same(args.png, [*inputs, args.output], "--png")
    if not np.isfinite(args.world_height):
        raise ValueError(f"--world-height: expected metres, got {args.world_height}")
    source: Any = scan_folders(args.images, args.cameras) if args.images else scan_bag(args.bag, args.cameras)
    cameras = source.cameras
    intrinsics = _load_intrinsics(args.intrinsics, cameras) if args.intrinsics else None
    local = threading.local()  # one OpenCV detector per thread

    def detect(gray: np.ndarray) -> Detection | None:
        if not hasattr(local, "detector"):
            local.detector = board.detector()
        return local.detector(gray)

    views = Views(cameras, [], {}, {}, {c: 0 for c in cameras})
    # detection releases the GIL: a few threads, and a short queue so images do not pile up
    workers = max(1, min(4, os.cpu_count() or 1))
    pending: deque[tuple[str, str, Future[Detection | None]]] = deque()

    def collect(limit: int) -> None:
        while len(pending) > limit:
            cam, frame, fut = pending.popleft()
            det = fut.result()
            if det is not None:
                views.detections[cam, frame] = det

    with ThreadPoolExecutor(workers) as pool:

        def visit(cam: str, frame: str, gray: np.ndarray) -> None:
            size = (gray.shape[1], gray.shape[0])
            if views.sizes.setdefault(cam, size) != size:
                raise ValueError(
                    f"camera {cam!r}: frame {frame} is {size[0]}x{size[1]}, its "
                    f"earlier images {views.sizes[cam][0]}x{views.sizes[cam][1]}"
                )
            views.images[cam] += 1
            pending.append((cam, frame, pool.submit(detect, gray)))
            collect(2 * workers)

        frames = source.read(visit, progress=not args.no_progress)
        collect(0)
    views.frames = source.frames if args.images else frames
    result = calibrate_rig(
        board, views, intrinsics, args.refine_intrinsics, args.world_frame, args.world_height, args.free_k3
    )
    if args.bag:
        result.calibration.image_topics.update(source.topics)
    save_calibration(result.calibration, args.output)
    print(format_report(result))
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if args.png:
        from .plot import write_rig_png

        obj = board.object_points()
        corners = obj[[0, board.inner[0] - 1, board.num_corners - 1, board.num_corners - board.inner[0]]]
        outlines = [corners @ R.T + t for R, t in result.board_poses.values()]
        write_rig_png(
            args.png,
            list(result.calibration.cameras.values()),
            outlines,
            f"{args.output}: {len(cameras)} cameras, {len(outlines)} board poses",
        )
        print(f"wrote {args.png}")
    print(f"wrote {args.output}: {len(cameras)} cameras")
    return 0
