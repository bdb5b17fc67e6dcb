"""`light3dpose video`: synchronized video files through the pipeline, offline, without ROS.

    light3dpose video --calibration rig.toml --videos DIR --trc out.trc
    light3dpose video --calibration rig.yaml --video c0=a.mp4 --video c1=b.mp4 -o out.mcap

Like `replay`, deterministic: every frame is stamped from its file's own timestamps (PTS, 0 at
the file's first frame) plus the camera's `--offset` (rig time = video time + offset), the
frames of all cameras go to our synchronizer in stamp order, every synchronized set is
processed (`--every N`: every Nth set; all frames are still decoded, so the sets stay those of
the whole videos), and the end of the videos flushes the synchronizer. `--start`/`--duration`
bound the rig time. Results go to any subset of the outputs (standalone/outputs.py); Ctrl-C or
SIGTERM stops the run and keeps complete outputs of every set before it (rc 130).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..calib.load import load_calibration
from ..calib.rig import Calibration
from ..media.video import MediaError, VideoFile, merged, open_videos, parse_assignments, videos_in
from ..sync import ApproximateTimeSynchronizer, SyncSet, usable_min_cameras
from .common import (
    add_estimator_arguments,
    add_output_arguments,
    build_estimator,
    close_outputs,
    load_config_with_overrides,
    output_options,
    setup_errors,
    sigterm_as_interrupt,
)
from .outputs import Outputs

LOG = logging.getLogger(__name__)


@dataclass
class VideoResult:
    stamps: list[int] = field(default_factory=list)  # one per processed set
    people: list[int] = field(default_factory=list)  # people per processed set
    frames: list[dict[str, int]] = field(default_factory=list)  # camera -> frame index, per set
    skipped: int = 0  # sets left out (bad images)
    decoded: dict[str, int] = field(default_factory=dict)  # frames read per camera
    sync_stats: dict[str, int] = field(default_factory=dict)
    written: list[Path] = field(default_factory=list)
    interrupted: bool = False
    seconds: float = 0.0


def synced_sets(
    videos: Mapping[str, VideoFile],
    queue_size: int,
    slop: float,
    min_cameras: int,
    stats: dict[str, int] | None = None,
) -> Iterator[SyncSet]:
    """The synchronized sets of the videos, in the order the synchronizer emits them (items:
    `media.video.Frame`); `stats` receives the synchronizer's counters at the end."""
    pending: list[SyncSet] = []
    sync = ApproximateTimeSynchronizer(
        list(videos),
        queue_size,
        slop,
        usable_min_cameras(min_cameras, len(videos), LOG.warning),
        pending.append,
    )
    try:
        for frame in merged(videos.values()):
            sync.add(frame.camera, frame.stamp_ns, frame)
            while pending:
                yield pending.pop(0)
        sync.flush()
        while pending:
            yield pending.pop(0)
    finally:
        if stats is not None:
            stats.update(sync.stats())
        for cam, (received, offset) in sync.never_used().items():
            LOG.warning(
                "camera %s: none of its %d frames made it into a set (its clock is "
                "%.3f s off the rig's: --offset %s=SECONDS?)",
                cam,
                received,
                offset,
                cam,
            )


def run_videos(
    videos: Mapping[str, VideoFile],
    estimator: Any,
    cfg: Any,
    outputs: Outputs,
    every: int = 1,
    progress: bool = True,
) -> VideoResult:
    """Every `every`-th synchronized set of `videos` through `estimator` into `outputs` (not
    closed here). Ctrl-C / SIGTERM end the loop early (`interrupted`)."""
    from tqdm import tqdm

    from ..estimator import EstimatorError
    from ..node_core.throttle import WARN_INTERVAL, Warnings
    from ..node_core.tracker_timeout import TrackerTimeout

    warn = Warnings(LOG.warning, WARN_INTERVAL)  # at most one per kind and interval
    # every Nth set: the tracker's timeout follows the wider gap between results (the nodes' rule)
    timeout = TrackerTimeout(estimator.tracker, every == 1, LOG.info)
    t0 = time.monotonic()
    out = VideoResult()
    total = sum(v.estimated_frames() for v in videos.values()) or None
    bar = tqdm(total=total, unit="frame", desc="video", disable=not progress, file=sys.stderr)
    done = 0
    count = 0
    try:
        for s in synced_sets(
            videos, cfg.sync.queue_size, cfg.sync.slop, cfg.sync.min_cameras, out.sync_stats
        ):
            read = sum(v.decoded for v in videos.values())
            bar.update(read - done)
            done = read
            count += 1
            if (count - 1) % every:
                continue
            images = {}
            for name, frame in s.items.items():
                try:
                    image = frame.image()
                    estimator.camera_for_image(name, image.shape[1], image.shape[0])
                except (ValueError, MemoryError) as exc:
                    warn(("frame", name), f"camera {name}: frame {frame.index} left out: {exc}")
                    continue
                images[name] = image
            try:
                if len(images) < 1:
                    raise EstimatorError("no usable image")
                timeout.update(s.stamp_ns)
                skeletons = estimator.estimate(images, s.stamp_ns)
            except EstimatorError as exc:
                warn("set", f"set at t = {s.stamp_ns / 1e9:.3f} s skipped: {exc}")
                out.skipped += 1
                continue
            views = (
                {n: estimator.camera_for_image(n, im.shape[1], im.shape[0]) for n, im in images.items()}
                if outputs.needs_images
                else None
            )
            outputs.write(
                s.stamp_ns,
                skeletons,
                len(images),
                images if outputs.needs_images else None,
                views,
                caption=f"set {len(out.stamps)}  t = {s.stamp_ns / 1e9:.3f} s  {len(skeletons)} people",
            )
            out.stamps.append(s.stamp_ns)
            out.people.append(len(skeletons))
            out.frames.append({n: f.index for n, f in s.items.items()})
            bar.set_postfix(sets=len(out.stamps), people=len(skeletons), refresh=False)
    except KeyboardInterrupt:
        out.interrupted = True
    finally:
        bar.close()
        out.decoded = {n: v.decoded for n, v in videos.items()}
        out.seconds = time.monotonic() - t0
    return out


def _seconds(value: str, what: str, allow_negative: bool = False) -> float:
    try:
        x = float(value)
    except ValueError:
        raise MediaError(f"{what}: expected seconds, got {value!r}") from None
    if not math.isfinite(x) or (x < 0 and not allow_negative):
        raise MediaError(
            f"{what}: expected a finite number of seconds{'' if allow_negative else ' >= 0'}, got {value!r}"
        )
    return x


def video_sources(args: argparse.Namespace, calib: Calibration) -> dict[str, VideoFile]:
    """The VideoFiles of --video / --videos, checked against the calibration."""
    videos: dict[str, str | Path] = {}
    if args.videos is not None:
        videos.update(videos_in(args.videos, calib.cameras))
    videos.update(parse_assignments(args.video, "--video"))
    if args.cameras:
        wanted = [c.strip() for c in args.cameras.split(",") if c.strip()]
        unknown = [c for c in wanted if c not in videos]
        if unknown:
            raise MediaError(f"--cameras: no video for {unknown} (videos: {sorted(videos)})")
        videos = {c: videos[c] for c in wanted}
    if not videos:
        raise MediaError("no videos: give --video CAM=PATH (repeat) or --videos DIR")
    unknown = sorted(set(videos) - set(calib.cameras))
    if unknown:
        raise MediaError(
            f"--video: camera(s) {unknown} not in {calib.source} (it has {sorted(calib.cameras)})"
        )
    if len(videos) < 2:
        raise MediaError(f"one camera ({next(iter(videos))}): 3D needs at least 2 videos")
    offsets = {
        cam: _seconds(v, f"--offset {cam}", allow_negative=True)
        for cam, v in parse_assignments(args.offset, "--offset").items()
    }
    stray = sorted(set(offsets) - set(videos))
    if stray:
        raise MediaError(f"--offset: camera(s) {stray} have no video (videos: {sorted(videos)})")
    start = _seconds(str(args.start), "--start")
    end = None if args.duration is None else start + _seconds(str(args.duration), "--duration")
    return open_videos(videos, offsets, start, end)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--calibration", type=Path, required=True, help="calibration file (any format we import)")
    p.add_argument(
        "--video", action="append", default=[], metavar="CAM=PATH", help="one camera's video (repeat)"
    )
    p.add_argument(
        "--videos",
        type=Path,
        default=None,
        metavar="DIR",
        help="a folder with one video per camera, named DIR/<camera>.<ext>",
    )
    p.add_argument("--cameras", default="", help="comma-separated subset of the cameras")
    p.add_argument(
        "--offset",
        action="append",
        default=[],
        metavar="CAM=SECONDS",
        help="shift a camera's frames: rig time = video time + SECONDS (repeat)",
    )
    p.add_argument("--start", default="0", help="rig time to start at, seconds (default 0)")
    p.add_argument("--duration", default=None, help="seconds of rig time to process")
    p.add_argument("--every", type=int, default=1, help="process every Nth synchronized set")
    add_output_arguments(p)
    add_estimator_arguments(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from ..estimator import EstimatorError

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    options = output_options(args)
    options.time_origin_ns = 0  # TRC Time = rig time (video time + offset)
    if options.nothing():
        print(
            "video: nothing to write: give -o OUT.mcap, --jsonl, --trc, --c3d, --overlay or --foxglove",
            file=sys.stderr,
        )
        return 2
    if args.every < 1:
        print(f"video: --every {args.every}: expected 1 or more", file=sys.stderr)
        return 2
    videos: dict[str, VideoFile] = {}
    try:
        calib = load_calibration(args.calibration)
        cfg = load_config_with_overrides(args)
        videos = video_sources(args, calib)
        inputs = [args.calibration, *[v.path for v in videos.values()]]
        options.check(inputs)
        est = build_estimator(cfg, calib, calib.subset(list(videos)).cameras)
        for cam, v in videos.items():  # a size that fits no calibrated camera: now
            try:
                est.camera_for_image(cam, v.width, v.height)
            except EstimatorError as exc:
                raise MediaError(f"{v.path}: {v.width}x{v.height} frames: {exc}") from exc
        outputs = Outputs(options, calib.subset(list(videos)).cameras, inputs)
    except setup_errors() as exc:
        for v in videos.values():
            v.close()
        print(f"video: {exc}", file=sys.stderr)
        return 2
    if outputs.view is not None:
        print(f"video: Foxglove live view on {outputs.view.url}", file=sys.stderr)
    for cam, v in videos.items():
        LOG.info(
            "camera %s: %s, %dx%d, %.3f fps%s",
            cam,
            v.path,
            v.width,
            v.height,
            v.fps,
            f", offset {v.offset_ns / 1e9:+.3f} s" if v.offset_ns else "",
        )
    try:
        with sigterm_as_interrupt():
            res = run_videos(videos, est, cfg, outputs, args.every, not args.no_progress)
    except BaseException:
        outputs.close(keep=False)  # an unexpected failure: no half outputs
        raise
    written = close_outputs(outputs, "video")
    if written is None:
        return 1
    people = ", ".join(str(p) for p in res.people[:20]) + (" ..." if len(res.people) > 20 else "")
    print(
        f"video: {len(res.stamps)} synchronized sets in {res.seconds:.1f} s; people per set: "
        f"[{people}]; {res.skipped} sets skipped; frames read {res.decoded}; "
        f"sync {res.sync_stats}"
    )
    for path in written:
        print(f"wrote {path.resolve()}")
    if res.interrupted:
        print("video: interrupted: the outputs hold every set before it", file=sys.stderr)
        return 130
    return 0
