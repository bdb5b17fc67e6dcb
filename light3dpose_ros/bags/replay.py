"""`light3dpose replay IN -o OUT.mcap [--png SHEET.png]`: a recorded bag through the node's
pipeline, offline.

The same `ApproximateTimeSynchronizer` and `Estimator` as the node, but deterministic: messages
are read in log order, every synchronized set is processed (no worker thread, nothing dropped
for being stale) and the end of the bag flushes the synchronizer. Results go to an MCAP
(MarkerArray, PoseArray, Skeleton3DArray, stamped with each set's stamp; `--include-inputs`
adds the camera topics and a /tf_static of the camera poses so Foxglove overlays skeletons on
the images). A damaged bag stops at the damage with an error that says where; the MCAP is
finalized in every case and holds every result before it.
"""

from __future__ import annotations

import argparse
import copy
import logging
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..calib.load import load_calibration
from ..calib.rig import Calibration, CalibrationError
from ..config import BACKENDS, PRECISIONS, Config, ConfigError, command_line_overrides, load_config
from ..geometry import Camera
from ..msgs.names import NODE_NAME, WORLD_FRAME
from ..msgs.sensor import camera_from_info, compressed_to_bgr, image_to_bgr, intrinsics_disagreement
from ..msgs.stamps import stamp_to_ns
from ..node_core.throttle import WARN_INTERVAL, Warnings
from ..outfiles import SameFileError, refuse_same
from ..types import Skeleton3D
from .msgtypes import CAMERA_INFO, COMPRESSED_IMAGE, deserialize
from .reader import BagDamage, BagError, BagReader
from .topics import CameraTopics, find_camera_topics
from .writer import BagWriter

LOG = logging.getLogger(__name__)
DEFAULT_FRAME = WORLD_FRAME


@dataclass
class ReplayResult:
    output: Path
    stamps: list[int] = field(default_factory=list)  # one per processed set, in order
    people: list[int] = field(default_factory=list)  # people per set
    skipped: int = 0  # sets with no decodable image
    rejected: dict[tuple[str, str], int] = field(default_factory=dict)  # (kind, camera) -> n
    damage: BagDamage | None = None
    png: Path | None = None
    sync_stats: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0


def find_calibration(bag: Path) -> Path:
    """The calibration beside a bag: IN/calibration.yaml, IN.yaml, IN.calibration.yaml."""
    candidates = [
        bag / "calibration.yaml",
        bag.with_suffix(".yaml"),
        bag.parent / f"{bag.name}.yaml",
        bag.parent / f"{bag.stem}.calibration.yaml",
    ]
    for c in candidates:
        if c.is_file() and c.resolve() != (bag / "metadata.yaml").resolve():
            return c
    raise CalibrationError(
        f"{bag}: no calibration file given (--calibration) and none beside "
        f"the bag (looked for {', '.join(str(c) for c in candidates)})"
    )


def _intrinsics(
    reader: BagReader, topics: dict[str, CameraTopics], calib: Calibration
) -> tuple[dict[str, Camera], dict[str, str]]:
    """Per camera: the first CameraInfo's intrinsics with the file's extrinsics (warned when
    they disagree), or the file's camera when the bag has no usable CameraInfo."""
    cams = {name: calib.cameras[name] for name in topics}
    frame_ids = {name: name for name in topics}
    by_topic = {t.info: name for name, t in topics.items() if t.info}
    todo = set(by_topic)
    if not todo:
        return cams, frame_ids
    for raw in reader.messages(todo):
        name = by_topic.get(raw.topic)
        if name is None or raw.topic not in todo:
            continue
        todo.discard(raw.topic)
        try:
            info = deserialize(raw.data, CAMERA_INFO)
            frame_ids[name] = str(info.header.frame_id) or name
            cam = camera_from_info(info, calib.cameras[name])
        except Exception as exc:  # undecodable or invalid: keep the file's intrinsics
            LOG.warning(
                "camera %s: CameraInfo on %s unusable (%s); using the calibration file's intrinsics",
                name,
                raw.topic,
                exc,
            )
        else:
            why = intrinsics_disagreement(calib.cameras[name], cam)
            if why:
                LOG.warning(
                    "camera %s: CameraInfo on %s disagrees with %s: %s; using CameraInfo",
                    name,
                    raw.topic,
                    calib.source,
                    why,
                )
            cams[name] = cam
        if not todo:
            break
    reader.damage = None  # the pre-pass may stop at damage; the main pass reports it
    return cams, frame_ids


def decode_image(msg: Any, msgtype: str) -> np.ndarray:
    return compressed_to_bgr(msg) if msgtype == COMPRESSED_IMAGE else image_to_bgr(msg)


class _Throttle:
    """At most one warning per kind and interval (seconds of wall time), whatever the camera
    (node_core.throttle.Warnings, the nodes' rule); every occurrence is counted by (kind, camera) for
    the summary."""

    def __init__(self, counts: dict[tuple[str, str], int], interval: float = WARN_INTERVAL) -> None:
        self.counts, self._warn = counts, Warnings(LOG.warning, interval)

    def warn(self, kind: str, camera: str, text: str, *args: Any) -> None:
        self.counts[(kind, camera)] = self.counts.get((kind, camera), 0) + 1
        self._warn(kind, text % args)


def rejected_summary(counts: dict[tuple[str, str], int]) -> str:
    """'rejected 4: bad image 3 (c1 2, c2 1); bad stamp 1 (c3 1)' or 'rejected 0'."""
    if not counts:
        return "rejected 0"
    kinds: dict[str, dict[str, int]] = {}
    for (kind, camera), n in sorted(counts.items()):
        kinds.setdefault(kind, {})[camera] = n
    parts = [
        f"{kind} {sum(c.values())} ({', '.join(f'{k} {v}' for k, v in c.items())})"
        for kind, c in kinds.items()
    ]
    return f"rejected {sum(counts.values())}: {'; '.join(parts)}"


@dataclass
class ReplayOptions:
    """What replay reads and writes besides the bag, the output and the config."""

    cameras: Sequence[str] | None = None  # None = the calibration's cameras found in the bag
    png: str | Path | None = None  # contact sheet path
    png_index: int | None = None  # which set goes on it (None = most people)
    include_inputs: bool = False  # copy the camera topics + a /tf_static of the rig
    frame_id: str = DEFAULT_FRAME  # world frame of the results
    topic_prefix: str = f"/{NODE_NAME}"  # the node's name: results on <prefix>/markers ...
    progress: bool = True  # tqdm bar on stderr
    foxglove: str | None = None  # [HOST:]PORT: a live Foxglove view of the run
    inputs: tuple[str | Path, ...] = ()  # other files read (config, model): never written


def replay(
    bag: str | Path,
    output: str | Path,
    calibration: Calibration,
    cfg: Config,
    options: ReplayOptions | None = None,
    estimator: Any = None,
) -> ReplayResult:
    """Run the bag through synchronizer + Estimator into `output` (.mcap); see the module doc.
    `estimator`: a ready Estimator to reuse (else one is built from `cfg` and the cameras)."""
    o = options or ReplayOptions()
    cameras, png, png_index = o.cameras, o.png, o.png_index
    from tqdm import tqdm

    from ..estimator import Estimator
    from ..sync import ApproximateTimeSynchronizer, ClockWatch, SyncSet, usable_min_cameras
    from .outputs import ResultTopics

    t0 = time.monotonic()
    cfg = copy.deepcopy(cfg)
    output = Path(output)
    for target, what in ((output, "output"), (png, "--png")):
        if target is not None:
            try:
                refuse_same(target, [bag, calibration.source, *o.inputs], what)
            except SameFileError as exc:
                raise BagError(str(exc)) from exc
    if output.suffix != ".mcap":
        raise BagError(f"{output}: the replay output must be a .mcap file")
    result = ResultTopics(o.topic_prefix, o.frame_id)
    with BagReader(bag) as reader:
        try:
            names = list(cameras) if cameras else _cameras_in_bag(reader, calibration)
            topics = find_camera_topics(reader.topics, names, calibration.subset(names), str(reader.path))
        except BagError as exc:
            if reader.damage is None:
                raise
            raise BagError(f"{reader.damage}; no camera topic before the damage") from exc
        cams, frame_ids = _intrinsics(reader, topics, calibration)
        if estimator is None:  # the grid on the calibration's space: the nodes' rule
            from ..estimator import SpaceError

            try:
                estimator = Estimator(cfg.estimator, cams, space=calibration.space)
            except SpaceError as exc:
                raise CalibrationError(f"{calibration.source}: key 'space': {exc}") from exc
        est = estimator
        image_topic = {t.image: name for name, t in topics.items()}
        msgtypes = {t.image: t.image_type for t in topics.values()}
        wanted = list(image_topic) + [t.info for t in topics.values() if t.info]
        if o.include_inputs:
            wanted += [t for t in ("/tf", "/tf_static") if t in reader.topics]

        out = ReplayResult(output=output)
        pending: list[SyncSet] = []
        sync = ApproximateTimeSynchronizer(
            names,
            cfg.sync.queue_size,
            cfg.sync.slop,
            usable_min_cameras(cfg.sync.min_cameras, len(names), LOG.warning),
            pending.append,
        )
        # contact sheet candidates: the first set of each people count (or the one asked for)
        sheets: dict[int, tuple[int, dict[str, np.ndarray], list[Skeleton3D], int]] = {}
        throttle = _Throttle(out.rejected)
        clocks = ClockWatch()

        view = None
        if o.foxglove is not None:  # the live view of the run (standalone/foxglove_view.py)
            from ..standalone.foxglove_view import FoxgloveView, parse_endpoint

            view = FoxgloveView(*parse_endpoint(o.foxglove), cams, o.frame_id)
            LOG.info("Foxglove live view on %s", view.url)
        with BagWriter(output, overwrite=True, keep_on_interrupt=True) as writer:
            result.declare(writer)
            if o.include_inputs:
                for t in wanted:
                    writer.add_topic(t, reader.topics[t])
                result.write_camera_tf(writer, cams, frame_ids, reader.start_time)

            def process(s: SyncSet) -> None:
                images: dict[str, np.ndarray] = {}
                for name, (msgtype, msg) in s.items.items():
                    try:
                        image = decode_image(msg, msgtype)
                        est.camera_for_image(name, image.shape[1], image.shape[0])
                    except ValueError as exc:  # ConvertError, EstimatorError: this camera only
                        throttle.warn(
                            "bad image",
                            name,
                            "camera %s: image on %s rejected: %s",
                            name,
                            topics[name].image,
                            exc,
                        )
                        continue
                    images[name] = image
                if not images:
                    out.skipped += 1
                    return
                try:
                    skeletons = list(est.estimate(images, s.stamp_ns))
                except ValueError as exc:  # EstimatorError
                    throttle.warn("set skipped", "-", "set at t = %.6f s skipped: %s", s.stamp_ns / 1e9, exc)
                    out.skipped += 1
                    return
                result.write(writer, s.stamp_ns, skeletons, len(images))
                if view is not None:
                    view.publish(s.stamp_ns, skeletons, len(images), images)
                index = len(out.stamps)
                out.stamps.append(s.stamp_ns)
                out.people.append(len(skeletons))
                key = len(skeletons) if png_index is None else 0
                if png is not None and (png_index == index or (png_index is None and key not in sheets)):
                    sheets[key] = (s.stamp_ns, images, skeletons, index)

            def drain() -> None:
                while pending:
                    process(pending.pop(0))

            try:
                bar = tqdm(
                    reader.messages(wanted),
                    total=reader.count(wanted),
                    unit="msg",
                    desc="replay",
                    disable=not o.progress,
                    file=sys.stderr,
                )
                for raw in bar:
                    if o.include_inputs:
                        writer.write(raw.topic, raw.log_time_ns, raw.data)
                    name = image_topic.get(raw.topic)
                    if name is None:
                        continue
                    try:
                        msg = deserialize(raw.data, msgtypes[raw.topic])
                    except Exception as exc:  # a corrupt message: skip it, the stream goes on
                        throttle.warn(
                            "undecodable",
                            name,
                            "%s: undecodable message at t = %.6f s: %s",
                            raw.topic,
                            raw.log_time_ns / 1e9,
                            exc,
                        )
                        continue
                    try:
                        sync.add(name, stamp_to_ns(msg.header.stamp), (msgtypes[raw.topic], msg))
                        for line in clocks.check(sync):
                            LOG.warning("%s", line)
                    except ValueError as exc:  # a stamp outside int64 nanoseconds
                        throttle.warn(
                            "bad stamp",
                            name,
                            "%s: message at t = %.6f s: %s",
                            raw.topic,
                            raw.log_time_ns / 1e9,
                            exc,
                        )
                        continue
                    drain()
                    bar.set_postfix(
                        sets=len(out.stamps), people=out.people[-1] if out.people else 0, refresh=False
                    )
                sync.flush()
                drain()
            finally:
                if view is not None:
                    view.close()
                out.damage = reader.damage
                out.sync_stats = sync.stats()
                for cam, (received, offset) in sync.never_used().items():
                    LOG.warning(
                        "camera %s: none of its %d images made it into a set (its "
                        "clock is %.3f s off the rig's at the end)",
                        cam,
                        received,
                        offset,
                    )
                    out.rejected[("never in a set", cam)] = received
        if png is not None and sheets:
            from .contact_sheet import contact_sheet, save_contact_sheet

            # a typical set: the most frequent people count (ties: more people), its first set
            counts = {k: out.people.count(k) for k in sheets}
            stamp, images, skeletons, index = sheets[max(counts, key=lambda k: (counts[k], k))]
            # the estimator's camera for each image's size (it rescales intrinsics as needed)
            views = {n: est.camera_for_image(n, im.shape[1], im.shape[0]) for n, im in images.items()}
            img = contact_sheet(
                images,
                views,
                skeletons,
                caption=f"{Path(bag).name}  set {index}  t = {stamp / 1e9:.3f} s  {len(skeletons)} people",
            )
            out.png = save_contact_sheet(png, img)
    out.seconds = time.monotonic() - t0
    return out


def _cameras_in_bag(reader: BagReader, calibration: Calibration) -> list[str]:
    """The calibration's cameras that have an image topic in the bag (all if topics are set)."""
    found = []
    for name in calibration.cameras:
        try:
            find_camera_topics(reader.topics, [name], calibration.subset([name]), str(reader.path))
            found.append(name)
        except BagError:
            continue
    if not found:
        # report with the first camera's specific error, which lists the bag's topics
        find_camera_topics(
            reader.topics,
            list(calibration.cameras)[:1],
            calibration.subset(list(calibration.cameras)[:1]),
            str(reader.path),
        )
    missing = sorted(set(calibration.cameras) - set(found))
    if missing and len(missing) < 10:
        LOG.info("%s: calibration cameras without images in the bag: %s", reader.path, missing)
    return found


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="rosbag2 directory, .mcap or .db3 file")
    parser.add_argument("-o", "--output", type=Path, required=True, help="output .mcap file")
    parser.add_argument(
        "--png", type=Path, default=None, help="write a contact sheet of one synchronized set to this PNG"
    )
    parser.add_argument(
        "--png-set",
        type=int,
        default=None,
        help="which set goes on the sheet (index; default: the first set with "
        "the most frequent number of people)",
    )
    parser.add_argument(
        "--calibration",
        type=Path,
        default=None,
        help="calibration file (default: IN/calibration.yaml or IN.yaml)",
    )
    parser.add_argument("--config", type=Path, default=None, help="config YAML (estimator, sync)")
    parser.add_argument(
        "--cameras",
        default="",
        help="comma-separated cameras (default: all calibration cameras found in the bag)",
    )
    parser.add_argument("--device", default=None, help="cpu, cuda, cuda:1 (overrides the config)")
    parser.add_argument("--model", default=None, help="volumetric checkpoint (overrides config)")
    parser.add_argument(
        "--backend",
        default=None,
        choices=BACKENDS,
        help="runs the 2D net + V2V (overrides the config; default auto)",
    )
    parser.add_argument(
        "--precision", default=None, choices=PRECISIONS, help="overrides the config (default auto)"
    )
    parser.add_argument(
        "--no-track",
        action="store_true",
        help="no tracking: every set on its own (for bags of unrelated frames)",
    )
    parser.add_argument(
        "--min-cameras", type=int, default=None, help="emit sets with at least this many cameras (0 = all)"
    )
    parser.add_argument(
        "--include-inputs",
        action="store_true",
        help="copy the camera topics into the output (+ /tf_static of the rig)",
    )
    parser.add_argument("--frame-id", default=DEFAULT_FRAME, help="world frame id of the results")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--foxglove",
        default=None,
        metavar="[HOST:]PORT",
        help="serve a live Foxglove view of the run on ws://HOST:PORT (default "
        "host 127.0.0.1; port 0 picks a free one)",
    )


def _read_files(args: argparse.Namespace) -> tuple[str | Path, ...]:
    """The files besides bag and calibration that replay reads (no output may be one)."""
    return tuple(p for p in (args.config, args.model) if p)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        cfg = load_config(args.config)
        calib = load_calibration(args.calibration or find_calibration(args.bag))
        command_line_overrides(
            cfg,
            args.device,
            args.model or None,  # an empty --model keeps the config's
            args.backend,
            args.precision,
            not args.no_track,
            args.min_cameras,
        )
    except (ConfigError, CalibrationError) as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 2
    cameras = [c.strip() for c in args.cameras.split(",") if c.strip()] or None
    from ..estimator import EstimatorError
    from ..model.volumetric import CheckpointError

    try:
        res = replay(
            args.bag,
            args.output,
            calib,
            cfg,
            ReplayOptions(
                cameras=cameras,
                png=args.png,
                png_index=args.png_set,
                include_inputs=args.include_inputs,
                frame_id=args.frame_id,
                progress=not args.no_progress,
                foxglove=args.foxglove,
                inputs=_read_files(args),
            ),
        )
    except (BagError, CalibrationError, EstimatorError, CheckpointError) as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 2
    people = ", ".join(str(p) for p in res.people[:20]) + (" ..." if len(res.people) > 20 else "")
    print(
        f"replay: {len(res.stamps)} synchronized sets in {res.seconds:.1f} s; people per set: "
        f"[{people}]; {res.skipped} sets skipped; {rejected_summary(res.rejected)}; "
        f"sync {res.sync_stats}"
    )
    print(f"MCAP: {res.output.resolve()}")
    if res.png:
        print(f"PNG:  {res.png.resolve()}")
    if res.damage is not None:
        print(
            f"replay: error: {res.damage}; the MCAP holds the {len(res.stamps)} sets before it",
            file=sys.stderr,
        )
        return 1
    return 0
