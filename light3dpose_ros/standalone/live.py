"""`light3dpose live`: cameras without ROS, a live Foxglove view, the outputs of `video`.

    light3dpose live --calibration rig.yaml --source left=0 --source right=/dev/video2 \\
        --foxglove 8765 --trc run.trc
    light3dpose live --calibration rig.yaml --source c0=a.mp4 --source c1=b.mp4 --loop ...

One grabbing thread per camera (media/grab.py: devices, stream URLs, files played at their own
rate), frames stamped at grab time with the system clock, then the node's own core
(node_core.NodeCore): our synchronizer, latest-only stages (pipelined: the 2D stage of the next
set beside the volumetric half of this one; stale sets are dropped, never queued), the same
Estimator and tracker. Each result goes to the outputs (standalone/outputs.py) and the Foxglove
view as it comes. A camera that stops delivering is warned about once (and again only after it
came back and stopped again); the others go on in sets of at least `--min-cameras` (default 2
here, the fewest 3D needs). Ctrl-C, SIGTERM or `--duration` end the run; every output is
closed complete (rc 0).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any

from ..calib.load import load_calibration
from ..media.grab import Grabber, SourceSpec, parse_source
from ..media.video import MediaError, VideoFile, parse_assignments
from ..node_core.core import NodeCore
from ..node_core.halves import FuseHalf, views_half
from ..node_core.stages import Job, estimate_stages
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
STARTUP_GRACE_S = 5.0  # a camera's first frame may take this long (devices, RTSP) unwarned


class LivePipeline:
    """Grabbers -> NodeCore (synchronizer + stages) -> Estimator -> Outputs."""

    def __init__(
        self,
        specs: list[SourceSpec],
        estimator: Any,
        cfg: Any,
        outputs: Outputs,
        pipelined: bool = True,
        loop: bool = False,
        max_rate: float = 0.0,
    ) -> None:
        self.est, self.outputs = estimator, outputs
        self.fuse_half = FuseHalf(estimator, False, LOG.info)
        stages, _ = estimate_stages(pipelined, self._views, self._fuse)
        self.core = NodeCore(
            [s.camera for s in specs],
            stages,
            LOG,
            queue_size=cfg.sync.queue_size,
            slop=cfg.sync.slop,
            min_cameras=cfg.sync.min_cameras,
            max_rate=max_rate,
        )
        origin = time.monotonic() + 0.5  # files of the run start together
        cams = estimator.cameras
        self.grabbers = [
            Grabber(
                s, self._frame, loop=loop, origin=origin, size=(cams[s.camera].width, cams[s.camera].height)
            )
            for s in specs
        ]
        self.people = 0

    def _frame(self, camera: str, stamp_ns: int, bgr: Any) -> None:
        self.core.add(camera, stamp_ns, bgr)

    def _views(self, job: Job) -> Job | None:
        images, maps = views_half(self.core, self.est, job)
        job.data = (maps, images)
        return job if images else None

    def _fuse(self, job: Job) -> Job:
        maps, images = job.data
        people = self.fuse_half(job, maps)
        show = self.outputs.needs_images
        views = {n: m.camera for n, m in maps.items()}
        self.outputs.write(
            job.stamp_ns,
            people,
            len(maps),
            images if show else None,
            views,
            caption=f"{time.strftime('%H:%M:%S', time.localtime(job.stamp_ns / 1e9))}  {len(people)} people",
        )
        job.people = self.people = len(people)
        return job

    def start(self) -> None:
        self.core.start()
        for g in self.grabbers:
            g.start()

    def stop(self) -> None:
        for g in self.grabbers:
            g.stop()
        self.core.close()  # a set in flight finishes its stage

    @property
    def sets(self) -> int:
        return self.core.counters.get("sets_processed", 0)


class SilentWatch:
    """Warns once when a camera stops delivering (and once more after each comeback)."""

    def __init__(self, grabbers: list[Grabber], after_s: float) -> None:
        self.grabbers, self.after_s = grabbers, after_s
        self.start = time.monotonic()
        self.silent: set[str] = set()

    def check(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        for g in self.grabbers:
            cam = g.spec.camera
            last = g.last_frame if g.last_frame is not None else self.start + STARTUP_GRACE_S
            if now - last > self.after_s and cam not in self.silent:
                self.silent.add(cam)
                why = f" ({g.error})" if g.error else ""
                LOG.warning(
                    "camera %s: no frame for %.1f s%s; going on with the other cameras", cam, now - last, why
                )
            elif cam in self.silent and now - last <= self.after_s:
                self.silent.discard(cam)
                LOG.info("camera %s: frames again", cam)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--calibration", type=Path, required=True, help="calibration file (any format we import)")
    p.add_argument(
        "--source",
        action="append",
        default=[],
        metavar="CAM=SPEC",
        help="a camera: /dev/videoN or N (V4L2), rtsp:// or http(s):// URL, or a "
        "video file played at its own rate (repeat)",
    )
    p.add_argument("--loop", action="store_true", help="play video files again at their end")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument(
        "--silent-after",
        type=float,
        default=2.0,
        help="seconds without a frame before a camera is warned about (default 2)",
    )
    p.add_argument(
        "--no-pipeline",
        action="store_true",
        help="run the 2D stage and the volumetric half one after the other",
    )
    p.add_argument(
        "--max-rate", type=float, default=0.0, help="sets per second at most (0 = as fast as they come)"
    )
    add_output_arguments(p)
    add_estimator_arguments(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _specs(args: argparse.Namespace, cameras: Any) -> list[SourceSpec]:
    sources = parse_assignments(args.source, "--source")
    if len(sources) < 2:
        raise MediaError("give at least 2 cameras: --source CAM=SPEC (repeat)")
    unknown = sorted(set(sources) - set(cameras))
    if unknown:
        raise MediaError(f"--source: camera(s) {unknown} not in the calibration (it has {sorted(cameras)})")
    specs = [parse_source(cam, spec) for cam, spec in sources.items()]
    for s in specs:  # a file that is no video: one line now, not a dead camera
        if s.kind == "file":
            VideoFile(s.camera, str(s.target)).close()
    return specs


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    options = output_options(args)
    if options.nothing():
        print(
            "live: nothing to show or write: give --foxglove [HOST:]PORT, -o OUT.mcap, "
            "--jsonl, --trc, --c3d or --overlay",
            file=sys.stderr,
        )
        return 2
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        print(f"live: --duration {args.duration}: expected seconds > 0", file=sys.stderr)
        return 2
    try:
        calib = load_calibration(args.calibration)
        cfg = load_config_with_overrides(args)
        specs = _specs(args, calib.cameras)
        if args.min_cameras is None and cfg.sync.min_cameras == 0:
            cfg.sync.min_cameras = min(2, len(specs))  # a dead camera stops nothing
        inputs = [args.calibration, *[s.target for s in specs if s.kind == "file"]]
        cams = calib.subset([s.camera for s in specs]).cameras
        options.check(inputs)
        est = build_estimator(cfg, calib, cams)
        outputs = Outputs(options, cams, inputs)
    except setup_errors() as exc:
        print(f"live: {exc}", file=sys.stderr)
        return 2
    if outputs.view is not None:
        print(f"live: Foxglove live view on {outputs.view.url}", file=sys.stderr, flush=True)
    for s in specs:
        LOG.info("camera %s: %s", s.camera, s.describe())
    pipe = LivePipeline(
        specs, est, cfg, outputs, pipelined=not args.no_pipeline, loop=args.loop, max_rate=args.max_rate
    )
    watch = SilentWatch(pipe.grabbers, args.silent_after)
    bar = tqdm(unit="set", desc="live", disable=args.no_progress, file=sys.stderr)
    end = None if args.duration is None else time.monotonic() + args.duration
    reason = "stopped"
    try:
        with sigterm_as_interrupt():
            pipe.start()
            next_report = time.monotonic() + 10.0
            while True:
                time.sleep(0.2)
                now = time.monotonic()
                watch.check(now)
                bar.update(pipe.sets - bar.n)
                bar.set_postfix(people=pipe.people, refresh=False)
                if now >= next_report:
                    LOG.info("%s", pipe.core.diagnostics().message)
                    next_report = now + 10.0
                if end is not None and now >= end:
                    reason = f"--duration {args.duration:g} s"
                    break
                if all(g.ended for g in pipe.grabbers):
                    pipe.core.flush(timeout=30.0)
                    reason = "every source ended"
                    break
    except KeyboardInterrupt:
        reason = "interrupted"
    except BaseException:
        bar.close()
        pipe.stop()
        outputs.close(keep=False)  # an unexpected failure: no half outputs
        raise
    bar.close()
    written = close_outputs(outputs, "live", pipe.stop)
    if written is None:
        return 1
    frames = {g.spec.camera: g.frames for g in pipe.grabbers}
    print(
        f"live: {reason}: {pipe.sets} sets; frames {frames}; dropped stale sets "
        f"{pipe.core.counters.get('dropped_stale_sets', 0)}"
    )
    for path in written:
        print(f"wrote {path.resolve()}")
    return 0
