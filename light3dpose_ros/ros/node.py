"""`light3dpose node` / `ros2 run light3dpose node`: N cameras in, 3D skeletons out, one process.

Subscribes per camera to an Image (or CompressedImage) and a CameraInfo topic with
`qos_profile_sensor_data`; matches the images with the approximate-time synchronizer; a worker
thread runs the Estimator on the newest synchronized set (older unprocessed sets are dropped and
counted, so memory stays bounded and the output never lags behind); publishes

- `~/markers` visualization_msgs/MarkerArray (per person: joints, limbs, id label; DELETEALL when
  people vanish), `~/poses` geometry_msgs/PoseArray (all joints, CMU14 order per person), both
  stamped with the synchronized set's stamp (its newest image) in the world frame `frame_id`;
- `/diagnostics` diagnostic_msgs/DiagnosticArray at `stats_period`: fps, latency (last image in
  -> skeletons out), and a counter for every drop and every rejected input.

Intrinsics come from CameraInfo (extrinsics always from the calibration file); a CameraInfo that
disagrees with the file is warned about. Bad input never stops the node: each kind of problem
is counted and warned about at most once per `warn_interval` per topic.
The Skeleton3DArray type (msg_defs/) is written to bags by `light3dpose replay`; live it needs an
interface package, which this pure-Python package does not build.

Parameters (defaults below; the same values ship in config/node.yaml) are declared up front and
read once; list-valued ones accept a YAML list or a comma-separated string.
"""
from __future__ import annotations

import argparse
import math
import threading
import time
import traceback
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Callable

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray
from rclpy.exceptions import InvalidTopicNameException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rcl_interfaces.msg import ParameterDescriptor
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from visualization_msgs.msg import MarkerArray

from ..config import Config, ConfigError, load_config
from ..geometry import Camera, CalibrationError, load_calibration
from ..sync import ApproximateTimeSynchronizer, SyncSet
from .convert import (ConvertError, camera_from_info, compressed_to_bgr, image_to_bgr,
                      intrinsics_disagreement, stamp_to_ns)
from .markers import MarkerStyle, SkeletonMarkers, pose_array, rclpy_factory

ACCEPTS_ROS_ARGS = True
NODE_NAME = "light3dpose"

# name -> (default, description). "" for list/space parameters = take it from the calibration.
PARAMETERS: dict[str, tuple[Any, str]] = {
    "calibration": ("", "calibration file (our YAML, Panoptic or VoxelPose JSON); required"),
    "cameras": ("", "camera names to use (list or comma-separated); empty = all in the file"),
    "image_topics": ("", "image topic per camera, same order; empty = the file's image_topic or "
                         "/<camera>/image_raw (+ /compressed when compressed; a camera name "
                         "starting with a digit gets cam_ in front: /cam_00_03/image_raw)"),
    "camera_info_topics": ("", "CameraInfo topic per camera; empty = the file's or "
                               "/<camera>/camera_info"),
    "compressed": (False, "subscribe to sensor_msgs/CompressedImage (JPEG/PNG) instead of Image"),
    "use_camera_info": (True, "intrinsics from CameraInfo (else the calibration file's)"),
    "config": ("", "optional light3dpose config YAML for keys these parameters do not cover"),
    "model": ("", "volumetric checkpoint; empty = the shipped model; 'identity' = untrained vote"),
    "device": ("cpu", "cpu, cuda, cuda:1, ..."),
    "precision": ("auto", "auto (bf16 on CUDA / CPUs with AMX), fp32, bf16"),
    "backend": ("auto", "runs the 2D net + V2V: auto (OpenVINO on CPUs, torch on CUDA), torch, "
                        "openvino, onnxruntime"),
    "input_width": (656, "2D network input width in pixels (multiple of 8)"),
    "input_height": (368, "2D network input height in pixels (multiple of 8)"),
    "space_center": ("", "centre of the detection space [x, y, z] m; empty = the file's space "
                         "or the config grid"),
    "space_size": ("", "size of the detection space [sx, sy, sz] m; empty = the file's space or "
                       "the config grid"),
    "peak_threshold": (0.3, "3D heatmap peak threshold"),
    "paf_threshold": (0.2, "3D PAF limb score threshold"),
    "min_joints": (8, "people need at least this many joints"),
    "refine": (True, "refine joints on the views' 2D heatmaps and complete missing ones "
                     "(decode/refine.py; much more precise joints, some ms per set)"),
    "tracking": (True, "stable ids + smoothing (the tracker)"),
    "track_timeout": (0.0, "seconds a track lives without a match; 0 = auto: the config's "
                           "(1 s), raised to 3x the time between results when these come slower "
                           "(else no track lives long enough to be confirmed)"),
    "min_cameras": (0, "sets with at least this many cameras are processed; 0 = all cameras"),
    "queue_size": (10, "synchronizer queue per camera (messages)"),
    "slop": (0.05, "synchronizer: max stamp spread within a set (seconds)"),
    "frame_id": ("world", "world frame of the outputs"),
    "max_rate": (0.0, "at most this many sets per second are processed (0 = as fast as possible)"),
    "marker_lifetime": (2.0, "seconds a marker stays without a refresh (0 = forever); longer "
                             "than the time between results, or markers flicker"),
    "pose_array_missing": ("skip", "missing joints in PoseArray: skip, or nan (14 per person)"),
    "stats_period": (1.0, "seconds between diagnostics messages"),
    "warn_interval": (5.0, "a kind of warning repeats at most once per this many seconds per topic"),
}

POSE_ARRAY_MISSING = ("skip", "nan")   # pose_array_missing values (a float NaN = "nan")
LIST_PARAMETERS = ("cameras", "image_topics", "camera_info_topics", "space_center", "space_size")


class NodeSetupError(RuntimeError):
    """A configuration the node cannot start with (calibration file, model, no cameras)."""


def _as_list(value: Any, key: str) -> list:
    if value is None or value == "":
        return []
    if isinstance(value, str):
        return [v for v in value.replace(",", " ").split() if v]
    if isinstance(value, (list, tuple)):
        return list(value)
    raise NodeSetupError(f"parameter {key!r}: expected a list or a comma-separated string, "
                         f"got {value!r}")


@dataclass
class Settings:
    """The node parameters, read once and checked."""

    calibration: str
    cameras: list[str]
    image_topics: list[str]
    camera_info_topics: list[str]
    compressed: bool
    use_camera_info: bool
    config: str
    model: str
    device: str
    precision: str
    backend: str
    input_width: int
    input_height: int
    space_center: list[float]
    space_size: list[float]
    peak_threshold: float
    paf_threshold: float
    min_joints: int
    refine: bool
    tracking: bool
    track_timeout: float
    min_cameras: int
    queue_size: int
    slop: float
    frame_id: str
    max_rate: float
    marker_lifetime: float
    pose_array_missing: str
    stats_period: float
    warn_interval: float

    @classmethod
    def from_values(cls, values: dict[str, Any]) -> "Settings":
        """Check types and ranges (every parameter is declared with dynamic typing, so that
        `slop:=1` works; the checks here give the clear errors)."""
        v = dict(values)
        missing = v["pose_array_missing"]
        if isinstance(missing, float) and math.isnan(missing):
            v["pose_array_missing"] = "nan"   # YAML reads an unquoted nan as a float NaN
        elif not isinstance(missing, str) or missing not in POSE_ARRAY_MISSING:
            raise NodeSetupError(f"parameter 'pose_array_missing': expected skip or nan, got "
                                 f"{missing!r}")
        for key in ("cameras", "image_topics", "camera_info_topics"):
            v[key] = [str(x) for x in _as_list(v[key], key)]
        for key in ("space_center", "space_size"):
            items = _as_list(v[key], key)
            if items and (len(items) != 3 or not all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) for x in items)):
                raise NodeSetupError(f"parameter {key!r}: expected 3 numbers, got {v[key]!r}")
            v[key] = [float(x) for x in items]
        for key, (default, _) in PARAMETERS.items():
            if key in LIST_PARAMETERS:
                continue
            value = v[key]
            ok = (isinstance(value, bool) if isinstance(default, bool) else
                  isinstance(value, int) and not isinstance(value, bool)
                  if isinstance(default, int) else
                  isinstance(value, (int, float)) and not isinstance(value, bool)
                  if isinstance(default, float) else isinstance(value, str))
            if not ok:
                raise NodeSetupError(f"parameter {key!r}: expected {type(default).__name__}, "
                                     f"got {value!r}")
            if isinstance(default, float):
                v[key] = float(value)
        for key in ("queue_size", "input_width", "input_height"):
            if v[key] < 1:
                raise NodeSetupError(f"parameter {key!r}: expected >= 1, got {v[key]}")
        for key in ("slop", "stats_period"):
            if not v[key] > 0:
                raise NodeSetupError(f"parameter {key!r}: expected > 0, got {v[key]}")
        if v["min_cameras"] < 0:
            raise NodeSetupError(f"parameter 'min_cameras': expected >= 0, got {v['min_cameras']}")
        return cls(**v)


class Throttle:
    """At most one warning per key per `interval` seconds; counts what it held back."""

    def __init__(self, interval: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval, self.clock = interval, clock
        self._last: dict[Any, float] = {}
        self._held: dict[Any, int] = {}
        self._lock = threading.Lock()

    def __call__(self, key: Any) -> int | None:
        """None = stay quiet; else the number of occurrences held back since the last warning."""
        now = self.clock()
        with self._lock:
            last = self._last.get(key)
            if last is not None and now - last < self.interval:
                self._held[key] = self._held.get(key, 0) + 1
                return None
            self._last[key] = now
            return self._held.pop(key, 0)


@dataclass
class _Period:
    """What happened since the last diagnostics message."""

    sets: int = 0
    latency_sum: float = 0.0
    latency_max: float = 0.0
    infer_sum: float = 0.0
    people: int = 0
    start: float = field(default_factory=time.monotonic)


RESULT_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)


def default_namespace(camera: str) -> str:
    """The topic namespace of a camera without configured topics: its name, made a valid ROS
    name token (`cam_` in front of a leading digit, other characters to `_`)."""
    token = "".join(c if c.isalnum() or c == "_" else "_" for c in camera)
    return f"cam_{token}" if not token or token[0].isdigit() else token


def _same_intrinsics(a: Camera, b: Camera) -> bool:
    return ((a.width, a.height) == (b.width, b.height) and np.array_equal(a.K, b.K)
            and np.array_equal(a.dist, b.dist))


class Light3DPoseNode(Node):
    """The single-process node (see the module docstring)."""

    USES_2D_STAGE = True   # images in: build the 2D stage at start (False: maps-only fusion)

    def __init__(self, node_name: str = NODE_NAME) -> None:
        super().__init__(node_name)
        for name, (default, description) in PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                description=description, dynamic_typing=True))
        self.settings = s = Settings.from_values(
            {name: self.get_parameter(name).value for name in PARAMETERS})
        self.log = self.get_logger()
        self.throttle = Throttle(s.warn_interval)
        self._lock = threading.Lock()                      # counters and the period stats
        self.counters: dict[str, int] = {}
        self._period = _Period()
        self._people_last = 0
        self.file_cameras, topics = self._cameras(s)
        self.estimator = self._estimator(s)
        self.log.info(self.estimator.describe())
        self._last_processed: int | None = None     # stamp of the last processed set
        self._gap: float | None = None              # smoothed stamp gap between processed sets
        self._base_timeout = (self.estimator.tracker.cfg.max_missed_seconds
                              if self.estimator.tracker is not None else 0.0)
        names = list(self.file_cameras)
        min_cameras = s.min_cameras
        if min_cameras > len(names):
            self.log.warning(f"min_cameras {min_cameras} > {len(names)} usable cameras: using all")
            min_cameras = 0
        try:
            self.sync = ApproximateTimeSynchronizer(names, s.queue_size, s.slop, min_cameras,
                                                    self._set_callback)
        except ValueError as exc:
            raise NodeSetupError(str(exc)) from exc
        self._cond = threading.Condition()                 # hand-off to the worker
        self._pending: SyncSet | None = None
        self._camera_updates: dict[str, Camera] = {}
        self._info_cameras: dict[str, Camera] = {}
        self._last_image: dict[str, float] = {}
        self._stop = threading.Event()
        self._make = rclpy_factory()
        self.markers = SkeletonMarkers(self._make, s.frame_id,
                                       MarkerStyle(lifetime=s.marker_lifetime))
        self.markers_pub = self.create_publisher(MarkerArray, "~/markers", RESULT_QOS)
        self.poses_pub = self.create_publisher(PoseArray, "~/poses", RESULT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        image_type = CompressedImage if s.compressed else Image
        self.subscriptions_ = []
        for name, (image_topic, info_topic) in topics.items():
            try:
                self.subscriptions_.append(self.create_subscription(
                    image_type, image_topic, partial(self._image_callback, name, image_topic),
                    qos_profile_sensor_data))
                self.subscriptions_.append(self.create_subscription(
                    CameraInfo, info_topic, partial(self._info_callback, name, info_topic),
                    qos_profile_sensor_data))
            except InvalidTopicNameException as exc:
                raise NodeSetupError(f"camera {name!r}: {exc}") from exc
            self.log.info(f"camera {name}: {image_type.__name__} on {image_topic}, CameraInfo on "
                          f"{info_topic}")
        self.create_timer(s.stats_period, self._stats_callback)
        self._worker = threading.Thread(target=self._worker_loop, name="light3dpose-infer",
                                        daemon=True)
        self._worker.start()
        self.log.info(f"publishing {self.markers_pub.topic_name} and {self.poses_pub.topic_name} "
                      f"in frame {s.frame_id!r}; min cameras {min_cameras or len(names)} of "
                      f"{len(names)}")

    # --- set-up -------------------------------------------------------------------------------
    def _cameras(self, s: Settings) -> tuple[dict[str, Camera], dict[str, tuple[str, str]]]:
        if not s.calibration:
            raise NodeSetupError("parameter 'calibration' is required (a calibration file)")
        try:
            self.calibration = calib = load_calibration(s.calibration)
        except CalibrationError as exc:
            raise NodeSetupError(str(exc)) from exc
        wanted = s.cameras or list(calib.cameras)
        for key in ("image_topics", "camera_info_topics"):
            given = getattr(s, key)
            if given and len(given) != len(wanted):
                raise NodeSetupError(f"parameter {key!r}: {len(given)} topics for {len(wanted)} "
                                     f"cameras {wanted}")
        cameras: dict[str, Camera] = {}
        topics: dict[str, tuple[str, str]] = {}
        for i, name in enumerate(wanted):
            if name not in calib.cameras:
                self._count("cameras_missing_from_calibration")
                self.get_logger().error(
                    f"camera {name!r} is not in the calibration {s.calibration} (it has "
                    f"{sorted(calib.cameras)}): running without it")
                continue
            cameras[name] = calib.cameras[name]
            ns = default_namespace(name)
            default_image = f"/{ns}/image_raw" + ("/compressed" if s.compressed else "")
            topics[name] = (
                s.image_topics[i] if s.image_topics else calib.image_topics.get(name, default_image),
                s.camera_info_topics[i] if s.camera_info_topics else
                calib.camera_info_topics.get(name, f"/{ns}/camera_info"))
        if not cameras:
            raise NodeSetupError(f"none of the cameras {wanted} is in {s.calibration}")
        return cameras, topics

    def _declare_extra(self, table: dict[str, tuple[Any, str]],
                       lists: tuple[str, ...] = ()) -> dict[str, Any]:
        """Declare a subclass's own parameters in `table` (besides PARAMETERS); their values.
        Only those in `lists` take dynamic typing (a YAML list or a string)."""
        for name, (default, description) in table.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                description=description, dynamic_typing=name in lists))
        return {name: self.get_parameter(name).value for name in table}

    def _estimator(self, s: Settings) -> Any:
        from ..estimator import Estimator, EstimatorError
        from ..model.volumetric import CheckpointError
        from ..model.voxels import grid_for_space
        try:
            cfg = load_config(s.config).estimator if s.config else Config().estimator
        except ConfigError as exc:
            raise NodeSetupError(str(exc)) from exc
        cfg.device, cfg.precision, cfg.model = s.device, s.precision, s.model
        cfg.backend = s.backend
        cfg.views2d.input_width, cfg.views2d.input_height = s.input_width, s.input_height
        cfg.decode.peak_threshold, cfg.decode.paf_threshold = s.peak_threshold, s.paf_threshold
        cfg.decode.min_joints = s.min_joints
        cfg.decode.refine = s.refine
        cfg.tracker.enabled = s.tracking
        if s.track_timeout > 0:
            cfg.tracker.max_missed_seconds = s.track_timeout
        cfg.grid = grid_for_space(cfg.grid, self.calibration.space, s.space_center, s.space_size)
        try:
            estimator = Estimator(cfg, self.file_cameras)
        except (EstimatorError, CheckpointError, ValueError) as exc:
            raise NodeSetupError(f"cannot build the estimator: {exc}") from exc
        if self.USES_2D_STAGE:
            try:
                _ = estimator.views2d  # build the 2D stage now: missing weights are a setup error
            except Exception as exc:  # the weights loader has its own error types
                raise NodeSetupError(f"cannot build the 2D stage: {exc}") from exc
        return estimator

    # --- callbacks (executor thread) ----------------------------------------------------------
    def _count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.counters[key] = self.counters.get(key, 0) + n

    def _reject(self, topic: str, kind: str, reason: str) -> None:
        """Count a rejected input and warn, throttled per (topic, kind)."""
        self._count(f"rejected_{kind}")
        held = self.throttle((topic, kind))
        if held is not None:
            more = f" ({held} more since the last warning)" if held else ""
            self.log.warning(f"{topic}: dropped a message: {reason}{more}")

    def _image_callback(self, name: str, topic: str, msg: Any) -> None:
        received = time.monotonic()
        decode = compressed_to_bgr if self.settings.compressed else image_to_bgr
        self._add_input(name, topic, msg, received, lambda: decode(msg), "images")

    def _add_input(self, name: str, topic: str, msg: Any, received: float,
                   convert: Callable[[], Any], counter: str) -> None:
        """Convert one input message and hand (item, received) to the synchronizer at the
        message's stamp; a failed conversion is a counted, throttled reject."""
        try:
            item = convert()
        except ConvertError as exc:
            self._reject(topic, exc.kind, str(exc))
            return
        except Exception as exc:  # a malformed message of another sort: same treatment
            self._reject(topic, "other", f"{type(exc).__name__}: {exc}")
            return
        self._count(counter)
        self._last_image[name] = received
        self.sync.add(name, stamp_to_ns(msg.header.stamp), (item, received))

    def _info_callback(self, name: str, topic: str, msg: CameraInfo) -> None:
        if not self.settings.use_camera_info:
            return
        file_cam = self.file_cameras[name]
        try:
            cam = camera_from_info(msg, file_cam)
        except ConvertError as exc:
            self._reject(topic, exc.kind, str(exc))
            return
        current = self._info_cameras.get(name)
        if current is not None and _same_intrinsics(current, cam):
            return
        self._info_cameras[name] = cam
        why = intrinsics_disagreement(file_cam, cam)
        if why:
            self._count("camera_info_disagreements")
            if self.throttle((topic, "disagree")) is not None:
                self.log.warning(f"{topic}: CameraInfo intrinsics disagree with "
                                 f"{self.settings.calibration}: {why}; using CameraInfo's")
        elif current is None:
            self.log.info(f"{topic}: CameraInfo agrees with the calibration file")
        with self._cond:
            self._camera_updates[name] = cam

    def _set_callback(self, sync_set: SyncSet) -> None:
        """Synchronizer output (outside its lock): keep only the newest set for the worker."""
        with self._cond:
            if self._pending is not None:
                self._count("dropped_stale_sets")
            self._pending = sync_set
            self._cond.notify()

    def _stats_callback(self) -> None:
        now = time.monotonic()
        with self._lock:
            period, self._period = self._period, _Period(start=now)
            values: dict[str, Any] = dict(self.counters)
        elapsed = max(now - period.start, 1e-9)
        fps = period.sets / elapsed
        latency = 1e3 * period.latency_sum / period.sets if period.sets else 0.0
        silent = sorted(n for n in self.file_cameras
                        if now - self._last_image.get(n, -1e9) > max(elapsed, 1.0))
        values.update({
            "fps": f"{fps:.2f}", "latency_ms_mean": f"{latency:.1f}",
            "latency_ms_max": f"{1e3 * period.latency_max:.1f}",
            "inference_ms_mean": f"{1e3 * period.infer_sum / period.sets:.1f}" if period.sets
            else "0.0",
            "people": self._people_last, "silent_cameras": ",".join(silent)})
        values.update({f"sync_{k}": v for k, v in self.sync.stats().items()})
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if silent else DiagnosticStatus.OK,
            name=f"{self.get_name()}: pipeline", hardware_id=self.get_fully_qualified_name(),
            message=f"{fps:.1f} fps, {latency:.0f} ms latency" + (
                f"; no images from {', '.join(silent)}" if silent else ""),
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        out = DiagnosticArray(status=[status])
        out.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(out)

    # --- the worker thread --------------------------------------------------------------------
    def _worker_loop(self) -> None:
        s = self.settings
        min_dt = 1.0 / s.max_rate if s.max_rate > 0 else 0.0
        next_start = 0.0
        while not self._stop.is_set():
            with self._cond:
                while not self._stop.is_set() and (
                        self._pending is None or time.monotonic() < next_start):
                    wait = 0.2 if self._pending is None else next_start - time.monotonic()
                    self._cond.wait(max(wait, 0.0))
                if self._stop.is_set():
                    return
                sync_set, self._pending = self._pending, None
                updates, self._camera_updates = self._camera_updates, {}
            assert sync_set is not None  # the wait above ends with a set or at stop
            next_start = time.monotonic() + min_dt
            try:
                self._adapt_tracker(sync_set.stamp_ns)
                self._process(sync_set, updates)
            except Exception as exc:  # never let one set take the worker down
                if self._stop.is_set() or not self.context.ok():   # shutting down (SIGTERM)
                    return
                self._count("inference_errors")
                if self.throttle(("worker", type(exc).__name__)) is not None:
                    self.log.error(f"processing the set at {sync_set.stamp_ns} failed: {exc}\n"
                                   f"{traceback.format_exc()}")

    def _process(self, sync_set: SyncSet, updates: dict[str, Camera]) -> None:
        images = {name: bgr for name, (bgr, _) in self._usable_images(sync_set, updates).items()}
        if not images:
            return
        last_in = max(received for _, received in sync_set.items.values())
        t0 = time.monotonic()
        people = self.estimator.estimate(images, sync_set.stamp_ns)
        t1 = time.monotonic()
        self._publish(people, sync_set.stamp_ns)
        self._record_set(sync_set, last_in, t1 - t0, len(people))

    def _usable_images(self, sync_set: SyncSet, updates: dict[str, Camera]
                       ) -> dict[str, tuple[Any, float]]:
        """Apply the CameraInfo updates; the set's (bgr, received) items whose image size fits
        their camera (the others are counted, throttled rejects)."""
        from ..estimator import EstimatorError
        for name, cam in updates.items():
            self.estimator.update_camera(name, cam)
        usable = {}
        for name, (bgr, received) in sync_set.items.items():
            try:
                self.estimator.camera_for_image(name, bgr.shape[1], bgr.shape[0])
            except EstimatorError as exc:
                self._reject(f"camera {name}", "image_size", str(exc))
                continue
            usable[name] = (bgr, received)
        return usable

    def _publish(self, people: list, stamp_ns: int) -> None:
        """The results of one set on ~/markers and ~/poses."""
        s = self.settings
        self.markers_pub.publish(self.markers.build(people, stamp_ns))
        self.poses_pub.publish(pose_array(self._make, people, stamp_ns, s.frame_id,
                                          s.pose_array_missing))

    def _record_set(self, sync_set: SyncSet, last_in: float, infer_s: float,
                    people: int) -> None:
        """Account one processed set in the diagnostics (latency from its last image in)."""
        latency = time.monotonic() - last_in
        with self._lock:
            p = self._period
            p.sets += 1
            p.latency_sum += latency
            p.latency_max = max(p.latency_max, latency)
            p.infer_sum += infer_s
            self._people_last = people
            self.counters["sets_processed"] = self.counters.get("sets_processed", 0) + 1
            if sync_set.missing:
                self.counters["partial_sets_processed"] = \
                    self.counters.get("partial_sets_processed", 0) + 1

    def _adapt_tracker(self, stamp_ns: int) -> None:
        """track_timeout 0 (auto): keep the tracker's timeout above 3x the stamp gap between
        processed sets (a slow CPU processes one set in several), so that tracks survive from
        one result to the next and can be confirmed."""
        tracker = self.estimator.tracker
        last, self._last_processed = self._last_processed, stamp_ns
        if tracker is None or self.settings.track_timeout > 0 or last is None or stamp_ns <= last:
            return
        gap = (stamp_ns - last) * 1e-9
        self._gap = gap if self._gap is None else 0.8 * self._gap + 0.2 * gap
        timeout = max(self._base_timeout, 3.0 * self._gap)
        if timeout > 1.2 * tracker.cfg.max_missed_seconds:
            self.log.info(f"results come every {self._gap:.2f} s: tracker timeout raised to "
                          f"{timeout:.1f} s (parameter track_timeout fixes it)")
        tracker.cfg.max_missed_seconds = timeout

    def close(self) -> None:
        """Stop the worker (called before destroy_node)."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        self._worker.join(timeout=10.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--calibration", help="calibration file (sets the 'calibration' parameter)")
    parser.add_argument("--cameras", help="comma-separated camera names (the 'cameras' parameter)")
    parser.add_argument("--model", help="volumetric checkpoint, or 'identity'")
    parser.add_argument("--device", help="cpu, cuda, ...")
    parser.add_argument("--params-file", help="a ROS 2 parameters YAML such as config/node.yaml "
                        "(node name light3dpose)")
    parser.epilog = ("Every node parameter can also be set with --ros-args -p NAME:=VALUE; "
                     "parameters: " + ", ".join(PARAMETERS))


def ros_arguments(args: argparse.Namespace) -> list[str]:
    """rclpy.init arguments: the user's --ros-args plus our options as parameter overrides."""
    out = ["light3dpose", *getattr(args, "ros_args", [])]
    extra: list[str] = []
    if args.params_file:
        extra += ["--params-file", args.params_file]
    for key in ("calibration", "cameras", "model", "device"):
        value = getattr(args, key)
        if value:
            extra += ["-p", f"{key}:={value}"]
    return out + (["--ros-args", *extra] if extra else [])


def spin(factory: Callable[[], Light3DPoseNode], args: argparse.Namespace, label: str) -> int:
    """rclpy.init, build the node, spin until Ctrl-C / SIGTERM / shutdown; 2 on a setup error."""
    rclpy.init(args=ros_arguments(args))
    node = None
    status = 0
    try:
        node = factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except NodeSetupError as exc:
        print(f"light3dpose {label}: {exc}", flush=True)
        status = 2
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return status


def run(args: argparse.Namespace) -> int:
    """Start the node; returns when it is shut down (Ctrl-C, SIGTERM, rclpy shutdown)."""
    return spin(Light3DPoseNode, args, "node")
