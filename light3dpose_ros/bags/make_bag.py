"""`light3dpose make-bag`: a rosbag2 bag from per-camera image folders.

Input: `DIR/<cam>/<cam>_<frame>.<jpg|png>` (the Panoptic demo layout) and a calibration file
(ours, Panoptic or VoxelPose). Per camera the bag gets an Image (bgr8) or CompressedImage (JPEG)
topic and a CameraInfo topic where the node looks for them (`msgs.names.camera_topics`), frame
id = the camera's namespace; frame k of every camera is stamped `start + k / rate` (+ an
optional deterministic per-camera jitter, to exercise the synchronizer). Images may be
downscaled; the intrinsics are scaled with them, and `--calib-out` writes the matching
calibration YAML with the topics.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

import cv2
import numpy as np

from ..calib.load import load_calibration
from ..calib.ours import save_calibration
from ..calib.rig import Calibration, CalibrationError
from ..geometry import Camera
from ..msgs.factory import rosbags_factory
from ..msgs.names import camera_namespace, camera_topics
from ..msgs.sensor import bgr_to_compressed, bgr_to_image, camera_to_info
from ..outfiles import SameFileError, refuse_same
from .msgtypes import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, typestore
from .writer import STORAGES, BagWriteError, BagWriter

LOG = logging.getLogger(__name__)
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
DEFAULT_START_NS = 1_700_000_000 * 1_000_000_000


@dataclass
class Frames:
    """Image files per camera and frame key."""

    cameras: list[str]
    frames: list[str]
    files: dict[tuple[str, str], Path]


def scan_folders(images: Path, cameras: Sequence[str] | None) -> Frames:
    """Find `<cam>/<cam>_<frame>.<ext>` files; frames = sorted keys present for every camera."""
    if not images.is_dir():
        raise SystemExit(f"make-bag: {images}: not a directory of per-camera image folders")
    names = (
        list(cameras)
        if cameras
        else sorted(
            p.name
            for p in images.iterdir()
            if p.is_dir() and any(f.suffix.lower() in IMAGE_SUFFIXES for f in p.iterdir())
        )
    )
    if not names:
        raise SystemExit(
            f"make-bag: {images}: no camera folders with images ({', '.join(IMAGE_SUFFIXES)}) inside"
        )
    files: dict[tuple[str, str], Path] = {}
    per_cam: dict[str, set[str]] = {}
    for cam in names:
        folder = images / cam
        if not folder.is_dir():
            raise SystemExit(f"make-bag: camera {cam!r}: no folder {folder}")
        keys = set()
        for f in folder.iterdir():
            if f.suffix.lower() in IMAGE_SUFFIXES:
                key = f.stem[len(cam) + 1 :] if f.stem.startswith(cam + "_") else f.stem
                files[(cam, key)] = f
                keys.add(key)
        if not keys:
            raise SystemExit(f"make-bag: camera {cam!r}: no images in {folder}")
        per_cam[cam] = keys
    common = set.intersection(*per_cam.values())
    for cam, keys in per_cam.items():
        if keys - common:
            LOG.warning(
                "camera %s: %d frame(s) not seen by every camera are left out: %s",
                cam,
                len(keys - common),
                sorted(keys - common)[:5],
            )
    if not common:
        raise SystemExit(f"make-bag: {images}: no frame is present for every camera {names}")
    return Frames(names, sorted(common), files)


@dataclass
class BagOptions:
    """How make-bag encodes and stamps the frames."""

    compressed: bool = True  # JPEG CompressedImage; False = Image bgr8
    scale: float = 1.0  # resize factor of the images (intrinsics follow)
    rate: float = 5.0  # frames per second of the stamps
    start_ns: int = DEFAULT_START_NS  # stamp of the first frame
    jitter_ms: float = 0.0  # per-camera constant offset, uniform in +-jitter_ms
    seed: int = 0  # of the jitter
    max_frames: int = 0  # 0 = every frame
    storage: str = "mcap"  # of a bag directory: mcap or sqlite3
    jpeg_quality: int = 90
    chunk_size: int = 1 << 20  # bytes per chunk of a single-file MCAP
    overwrite: bool = False


def make_bag(
    images: Path,
    out: Path,
    calibration: Calibration,
    cameras: Sequence[str] | None = None,
    options: BagOptions | None = None,
) -> tuple[Calibration, list[int]]:
    """Write the bag; returns the calibration of the written images (with topics) and the
    frames' nominal stamps (ns)."""
    o = options or BagOptions()
    frames = scan_folders(images, cameras)
    missing = [c for c in frames.cameras if c not in calibration.cameras]
    if missing:
        raise SystemExit(
            f"make-bag: cameras {missing} are not in the calibration "
            f"{calibration.source} (it has {sorted(calibration.cameras)})"
        )
    for key, value in (("--rate", o.rate), ("--scale", o.scale)):
        if not 0 < value < 1e9:
            raise SystemExit(f"make-bag: {key} must be a finite number > 0, got {value}")
    keys = frames.frames[: o.max_frames] if o.max_frames > 0 else frames.frames
    period = int(round(1e9 / o.rate))
    rng = np.random.default_rng(o.seed)
    offsets = {
        c: int(round(o * 1e6))
        for c, o in zip(frames.cameras, rng.uniform(-o.jitter_ms, o.jitter_ms, len(frames.cameras)))
    }
    out_cams: dict[str, Camera] = {}
    image_topics: dict[str, str] = {}
    info_topics: dict[str, str] = {}
    stamps = [o.start_ns + k * period for k in range(len(keys))]
    make = rosbags_factory(typestore())
    with BagWriter(out, storage=o.storage, overwrite=o.overwrite, chunk_size=o.chunk_size) as bag:
        for cam in frames.cameras:
            image_topics[cam], info_topics[cam] = camera_topics(cam, o.compressed)
            bag.add_topic(image_topics[cam], COMPRESSED_IMAGE if o.compressed else IMAGE)
            bag.add_topic(info_topics[cam], CAMERA_INFO)
        for k, key in enumerate(keys):
            for cam in frames.cameras:
                path = frames.files[(cam, key)]
                bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
                if bgr is None:
                    raise SystemExit(f"make-bag: {path}: not a readable image")
                src = calibration.cameras[cam]
                if (bgr.shape[1], bgr.shape[0]) != (src.width, src.height):
                    raise SystemExit(
                        f"make-bag: {path}: image is {bgr.shape[1]}x{bgr.shape[0]} "
                        f"but the calibration says {src.width}x{src.height}"
                    )
                if o.scale != 1.0:
                    size = (max(1, round(src.width * o.scale)), max(1, round(src.height * o.scale)))
                    bgr = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
                camera = src.scaled(bgr.shape[1], bgr.shape[0])
                out_cams[cam] = camera
                stamp = stamps[k] + offsets[cam]
                frame_id = camera_namespace(cam)
                bag.write_msg(info_topics[cam], stamp, camera_to_info(make, camera, stamp, frame_id))
                bag.write_msg(
                    image_topics[cam],
                    stamp,
                    bgr_to_compressed(make, bgr, stamp, frame_id, "jpeg", o.jpeg_quality)
                    if o.compressed
                    else bgr_to_image(make, bgr, stamp, frame_id, "bgr8"),
                )
    calib = Calibration(out_cams, calibration.space, image_topics, info_topics, str(out))
    return calib, stamps


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--images",
        required=True,
        type=Path,
        help="folder with one sub-folder of images per camera (<cam>/<cam>_<frame>.jpg)",
    )
    parser.add_argument(
        "--cameras", default="", help="comma-separated camera names (default: every sub-folder)"
    )
    parser.add_argument(
        "--calibration",
        type=Path,
        default=None,
        help="calibration file (default: IMAGES/camera_parameters.json)",
    )
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        type=Path,
        help="output bag: a directory (rosbag2) or a file ending in .mcap",
    )
    parser.add_argument(
        "--storage", choices=STORAGES, default="mcap", help="storage of a bag directory (default mcap)"
    )
    parser.add_argument(
        "--raw", action="store_true", help="sensor_msgs/Image bgr8 instead of JPEG CompressedImage"
    )
    parser.add_argument("--scale", type=float, default=1.0, help="resize factor (e.g. 0.5)")
    parser.add_argument("--jpeg-quality", type=int, default=90)
    parser.add_argument("--rate", type=float, default=5.0, help="frames per second of the stamps")
    parser.add_argument(
        "--start",
        type=Decimal,
        default=Decimal(DEFAULT_START_NS) / 10**9,
        help="stamp of the first frame, seconds (exact to the nanosecond)",
    )
    parser.add_argument(
        "--jitter-ms",
        type=float,
        default=0.0,
        help="per-camera constant stamp offset, uniform in +-J ms (seeded)",
    )
    parser.add_argument("--frames", type=int, default=0, help="at most this many frames (0 = all)")
    parser.add_argument(
        "--calib-out",
        type=Path,
        default=None,
        help="write the calibration of the bag's images (our YAML, with topics)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    calib_path = args.calibration or args.images / "camera_parameters.json"
    try:
        calibration = load_calibration(calib_path)
    except CalibrationError as exc:
        print(f"make-bag: {exc}", file=sys.stderr)
        return 2
    cameras = [c.strip() for c in args.cameras.split(",") if c.strip()] or None
    if not (args.start.is_finite() and 0 <= args.start < 10**10):
        print(f"make-bag: --start must be seconds in [0, 1e10), got {args.start}", file=sys.stderr)
        return 2
    try:
        refuse_same(args.output, [args.images, calib_path], "output bag")
        if args.calib_out:
            refuse_same(args.calib_out, [args.images, calib_path], "--calib-out")
        calib, stamps = make_bag(
            args.images,
            args.output,
            calibration,
            cameras,
            BagOptions(
                compressed=not args.raw,
                scale=args.scale,
                rate=args.rate,
                start_ns=int(args.start * 10**9),
                jitter_ms=args.jitter_ms,
                max_frames=args.frames,
                storage=args.storage,
                jpeg_quality=args.jpeg_quality,
                overwrite=args.overwrite,
            ),
        )
    except (BagWriteError, SameFileError) as exc:
        print(f"make-bag: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # make_bag's input errors (the bag was not written)
        if not isinstance(exc.code, str):
            raise
        print(exc.code, file=sys.stderr)
        return 2
    if args.calib_out:
        args.calib_out.parent.mkdir(parents=True, exist_ok=True)
        save_calibration(calib, args.calib_out)
    size = sum(
        p.stat().st_size
        for p in ([args.output] if args.output.is_file() else args.output.rglob("*"))
        if p.is_file()
    )
    print(
        f"wrote {args.output}: {len(calib.cameras)} cameras x {len(stamps)} frames, "
        f"{size / 1e6:.1f} MB" + (f"; calibration {args.calib_out}" if args.calib_out else "")
    )
    return 0
