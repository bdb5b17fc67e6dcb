"""What the three nodes share on the ROS side: parameters in, the rig's cameras and topics,
the Estimator, CameraInfo checks, result publishers, /diagnostics, the command line and `spin`.

Each node composes these with a `node_core.NodeCore`; none of them subclasses another node.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidTopicNameException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from visualization_msgs.msg import MarkerArray

from ..calib.load import load_calibration
from ..calib.rig import CalibrationError
from ..config import ConfigError
from ..geometry import Camera
from ..msgs.names import NODE_NAME, camera_topics
from ..msgs.results import MarkerStyle, SkeletonMarkers, pose_array
from ..msgs.sensor import (
    ConvertError,
    camera_from_info,
    compressed_to_bgr,
    image_to_bgr,
    intrinsics_disagreement,
)
from ..msgs.stamps import stamp_to_ns
from ..node_core.core import NodeCore
from .messages import rclpy_factory
from .params import (
    FuseSettings,
    InputSettings,
    ModelSettings,
    Table,
    Views2DSettings,
    estimator_config,
    placement,
    settings,
)
from .skeleton_topic import SkeletonTopic

T = TypeVar("T")
RESULT_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)


class NodeSetupError(RuntimeError):
    """A configuration the node cannot start with (calibration file, model, no cameras)."""


def read_parameters(node: Node, table: Table, cls: type[T]) -> T:
    """Declare the parameters of `table` on `node` (dynamic typing: `slop:=1` works) and read
    them once into `cls` (params.settings: the one config loader checks them)."""
    for name, (default, description) in table.items():
        node.declare_parameter(
            name, default, ParameterDescriptor(description=description, dynamic_typing=True)
        )
    try:
        return settings(cls, {name: node.get_parameter(name).value for name in table})
    except ConfigError as exc:
        raise NodeSetupError(str(exc)) from exc


@dataclass
class Rig:
    """The calibration and the cameras a node uses, with their image + CameraInfo topics."""

    calibration: Any
    cameras: dict[str, Camera]
    topics: dict[str, tuple[str, str]]
    wanted: list[str]
    missing: list[str] = field(default_factory=list)  # asked for, not in the calibration


def load_rig(s: InputSettings, log: Any) -> Rig:
    """The calibration file's cameras named in `s.cameras` (all if empty) and their topics:
    given ones, else the file's, else `msgs.names.camera_topics`. A camera not in the file is an
    error in the log, not fatal."""
    if not s.calibration:
        raise NodeSetupError("parameter 'calibration' is required (a calibration file)")
    try:
        calib = load_calibration(s.calibration)
    except CalibrationError as exc:
        raise NodeSetupError(str(exc)) from exc
    wanted = s.cameras or list(calib.cameras)
    for key in ("image_topics", "camera_info_topics"):
        given = getattr(s, key)
        if given and len(given) != len(wanted):
            raise NodeSetupError(f"parameter {key!r}: {len(given)} topics for {len(wanted)} cameras {wanted}")
    rig = Rig(calib, {}, {}, wanted)
    for i, name in enumerate(wanted):
        if name not in calib.cameras:
            rig.missing.append(name)
            log.error(
                f"camera {name!r} is not in the calibration {s.calibration} (it has "
                f"{sorted(calib.cameras)}): running without it"
            )
            continue
        rig.cameras[name] = calib.cameras[name]
        default_image, default_info = camera_topics(name, s.compressed)
        rig.topics[name] = (
            s.image_topics[i] if s.image_topics else calib.image_topics.get(name, default_image),
            s.camera_info_topics[i]
            if s.camera_info_topics
            else calib.camera_info_topics.get(name, default_info),
        )
    if not rig.cameras:
        raise NodeSetupError(f"none of the cameras {wanted} is in {s.calibration}")
    return rig


def make_core(node: Node, rig: Rig, s: InputSettings, stages: list) -> NodeCore:
    """The node's NodeCore on the rig's cameras, logging through the node's logger; counts the
    cameras missing from the calibration; /diagnostics every `stats_period`."""
    try:
        core = NodeCore(
            list(rig.cameras),
            stages,
            node.get_logger(),
            queue_size=s.queue_size,
            slop=s.slop,
            min_cameras=s.min_cameras,
            warn_interval=s.warn_interval,
            max_rate=s.max_rate,
            stopping=lambda: not node.context.ok(),
        )
    except ValueError as exc:
        raise NodeSetupError(str(exc)) from exc
    if rig.missing:
        core.count("cameras_missing_from_calibration", len(rig.missing))
    DiagnosticsPublisher(node, core, s.stats_period)
    return core


def node_estimator(s: ModelSettings, rig: Rig, log: Any) -> Any:
    """The node's Estimator from its parameters (`params.estimator_config`): both halves for
    NodeSettings, only the 2D half for a node without FuseSettings, only the volumetric half
    (`Estimator.for_maps`) for one without Views2DSettings; the grid placed on the detection
    space (`params.placement`) and `describe()` logged where it has the volumetric half. The
    2D stage is loaded now (missing weights are a setup error, not a failure on the first
    frame); every failure is a NodeSetupError."""
    from ..estimator import Estimator, EstimatorError
    from ..model.volumetric import CheckpointError

    views = s if isinstance(s, Views2DSettings) else None
    fuse = s if isinstance(s, FuseSettings) else None
    try:
        cfg = estimator_config(s, views, fuse)
    except ConfigError as exc:
        raise NodeSetupError(str(exc)) from exc
    space = placement(fuse, rig.calibration.space) if fuse is not None else {}
    try:
        estimator = (
            Estimator(cfg, rig.cameras, volumetric=fuse is not None, **space)
            if views is not None
            else Estimator.for_maps(cfg, rig.cameras, **space)
        )
    except (EstimatorError, CheckpointError, ValueError) as exc:
        raise NodeSetupError(f"cannot build the estimator: {exc}") from exc
    if views is not None:
        try:
            _ = estimator.views2d  # builds the 2D stage
        except Exception as exc:  # the weights loader has its own error types
            raise NodeSetupError(f"cannot build the 2D stage: {exc}") from exc
    if fuse is not None:
        log.info(estimator.describe())
    return estimator


def image_input(core: NodeCore, name: str, topic: str, decode: Callable[[Any], Any], msg: Any) -> None:
    """An image message of camera `name` into the core (`convert_input`, counter "images")."""
    received = time.monotonic()
    convert_input(core, name, topic, stamp_to_ns(msg.header.stamp), received, lambda: decode(msg), "images")


def subscribe(node: Node, topic: str, msg_type: Any, callback: Callable[[Any], None], camera: str) -> Any:
    """A sensor-data subscription; a bad topic name is a setup error naming the camera."""
    try:
        return node.create_subscription(msg_type, topic, callback, qos_profile_sensor_data)
    except InvalidTopicNameException as exc:
        raise NodeSetupError(f"camera {camera!r}: {exc}") from exc


IMAGE_TYPES: dict[str, tuple[Any, Callable[[Any], np.ndarray]]] = {
    "sensor_msgs/msg/Image": (Image, image_to_bgr),
    "sensor_msgs/msg/CompressedImage": (CompressedImage, compressed_to_bgr),
}


def image_type_name(topic: str, compressed: bool) -> str:
    """The image type to subscribe `topic` with before anyone publishes it: CompressedImage
    when `compressed` or the name ends in /compressed (image_transport's name), else Image."""
    return (
        "sensor_msgs/msg/CompressedImage"
        if compressed or topic.rstrip("/").endswith("/compressed")
        else "sensor_msgs/msg/Image"
    )


class ImageSubscriptions:
    """Camera image subscriptions that follow the type each topic is published with.

    A subscription of the wrong type never matches its publisher and nothing says so; every
    `period` seconds the graph's types are compared, and a topic published only as the other
    image type is warned about (naming topic and both types) and subscribed again with it.
    `callback(decode, msg)` gets the decoder of the type in use.
    """

    def __init__(self, node: Node, period: float = 2.0) -> None:
        self.node = node
        self._subs: dict[str, tuple[str, str, Callable[[Any, Any], None], Any]] = {}
        self._warned: set[tuple[str, str]] = set()
        node.create_timer(period, self.check)

    def add(
        self,
        camera: str,
        topic: str,
        compressed: bool,
        callback: Callable[[Callable[[Any], np.ndarray], Any], None],
    ) -> str:
        """Subscribe `topic` (see image_type_name); returns the type name used."""
        name = image_type_name(topic, compressed)
        self._subscribe(camera, topic, name, callback)
        return name

    def _subscribe(
        self,
        camera: str,
        topic: str,
        type_name: str,
        callback: Callable[[Callable[[Any], np.ndarray], Any], None],
    ) -> None:
        msg_type, decode = IMAGE_TYPES[type_name]
        sub = subscribe(self.node, topic, msg_type, lambda msg: callback(decode, msg), camera)
        self._subs[topic] = (camera, type_name, callback, sub)

    def check(self) -> None:
        """Compare each topic's published types with the subscribed one (timer)."""
        for topic, (camera, ours, callback, sub) in list(self._subs.items()):
            published = sorted({i.topic_type for i in self.node.get_publishers_info_by_topic(topic)})
            types = [t for t in published if t != ours]
            if not types or ours in published:
                continue
            usable = [t for t in types if t in IMAGE_TYPES]
            if (topic, types[0]) in self._warned:
                continue
            self._warned.add((topic, types[0]))
            if not usable:
                self.node.get_logger().warning(
                    f"camera {camera}: {topic} is published as {', '.join(types)}, not as "
                    f"{ours}: no image of it can arrive"
                )
                continue
            self.node.get_logger().warning(
                f"camera {camera}: {topic} is published as {usable[0]} but was subscribed as "
                f"{ours}; subscribing as {usable[0]}"
            )
            self.node.destroy_subscription(sub)
            self._subscribe(camera, topic, usable[0], callback)


def _same_intrinsics(a: Camera, b: Camera) -> bool:
    return (
        (a.width, a.height) == (b.width, b.height)
        and np.array_equal(a.K, b.K)
        and np.array_equal(a.dist, b.dist)
    )


class CameraInfoWatch:
    """CameraInfo -> the camera's intrinsics for the core (`NodeCore.camera_update`) when they
    change; a disagreement with the calibration file is counted and warned about (throttled)."""

    def __init__(self, core: NodeCore, file_cameras: dict[str, Camera], calibration: str, log: Any) -> None:
        self.core, self.file_cameras, self.calibration, self.log = (core, file_cameras, calibration, log)
        self.current: dict[str, Camera] = {}

    def __call__(self, name: str, topic: str, msg: CameraInfo) -> None:
        file_cam = self.file_cameras[name]
        try:
            cam = camera_from_info(msg, file_cam)
        except ConvertError as exc:
            self.core.reject(topic, exc.kind, str(exc))
            return
        current = self.current.get(name)
        if current is not None and _same_intrinsics(current, cam):
            return
        self.current[name] = cam
        why = intrinsics_disagreement(file_cam, cam)
        if why:
            self.core.count("camera_info_disagreements")
            self.core.warn(
                (topic, "disagree"),
                f"{topic}: CameraInfo intrinsics disagree with {self.calibration}: {why}; using CameraInfo's",
            )
        elif current is None:
            self.log.info(f"{topic}: CameraInfo agrees with the calibration file")
        self.core.camera_update(name, cam)


def convert_input(
    core: NodeCore,
    name: str,
    topic: str,
    stamp_ns: int,
    received: float,
    convert: Callable[[], Any],
    counter: str,
) -> None:
    """Convert one input message and hand it to the core at its stamp; a failed conversion is
    a counted, throttled reject (`rejected_<kind>`)."""
    try:
        item = convert()
    except ConvertError as exc:
        core.reject(topic, exc.kind, str(exc))
        return
    except Exception as exc:  # a malformed message of another sort: same treatment
        core.reject(topic, "other", f"{type(exc).__name__}: {exc}")
        return
    core.add(name, stamp_ns, item, received, counter)


class ResultPublisher:
    """`~/markers` (MarkerArray), `~/poses` (PoseArray) and `~/skeletons` (Skeleton3DArray, where
    light3dpose_msgs is built: ros/skeleton_topic.py) of one set's people, one stamp and frame."""

    def __init__(self, node: Node, s: FuseSettings) -> None:
        self.frame_id, self.missing = s.frame_id, s.pose_array_missing
        self.make = rclpy_factory()
        self.markers = SkeletonMarkers(self.make, s.frame_id, MarkerStyle(lifetime=s.marker_lifetime))
        self.markers_pub = node.create_publisher(MarkerArray, "~/markers", RESULT_QOS)
        self.poses_pub = node.create_publisher(PoseArray, "~/poses", RESULT_QOS)
        self.skeletons = SkeletonTopic(node, RESULT_QOS, self.make, s.frame_id)

    def __call__(self, people: list, stamp_ns: int, num_cameras: int = 0) -> None:
        self.markers_pub.publish(self.markers.build(people, stamp_ns))
        self.poses_pub.publish(pose_array(self.make, people, stamp_ns, self.frame_id, self.missing))
        self.skeletons.publish(people, stamp_ns, num_cameras)

    def describe(self) -> str:
        return (
            f"publishing {self.markers_pub.topic_name}, {self.poses_pub.topic_name} and "
            f"{self.skeletons.topic_name} in frame {self.frame_id!r}"
        )


class DiagnosticsPublisher:
    """/diagnostics every `period` seconds from `NodeCore.diagnostics()`."""

    def __init__(self, node: Node, core: NodeCore, period: float) -> None:
        self.node, self.core = node, core
        self.pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        node.create_timer(period, self.callback)

    def callback(self) -> None:
        d = self.core.diagnostics()
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if d.warn else DiagnosticStatus.OK,
            name=f"{self.node.get_name()}: pipeline",
            hardware_id=self.node.get_fully_qualified_name(),
            message=d.message,
            values=[KeyValue(key=k, value=v) for k, v in d.values.items()],
        )
        out = DiagnosticArray(status=[status])
        out.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(out)


# --- command line -----------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser, parameters: Table) -> None:
    parser.add_argument("--calibration", help="calibration file (sets the 'calibration' parameter)")
    parser.add_argument("--cameras", help="comma-separated camera names (the 'cameras' parameter)")
    parser.add_argument("--model", help="volumetric checkpoint, or 'identity'")
    parser.add_argument("--device", help="cpu, cuda, ...")
    parser.add_argument(
        "--params-file", help="a ROS 2 parameters YAML such as config/node.yaml (node name light3dpose)"
    )
    parser.epilog = (
        "Every node parameter can also be set with --ros-args -p NAME:=VALUE; "
        "parameters: " + ", ".join(parameters)
    )


def node_command(
    factory: Callable[[], Any], parameters: Table, label: str
) -> tuple[Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]:
    """A node module's `add_arguments(parser)` and `run(args)` for cli.py: the common options
    (the node's parameters listed in the help) and `spin` of `factory` until shutdown."""

    def add_node_arguments(parser: argparse.ArgumentParser) -> None:
        add_arguments(parser, parameters)

    def run(args: argparse.Namespace) -> int:
        return spin(factory, args, label)

    return add_node_arguments, run


def ros_arguments(args: argparse.Namespace) -> list[str]:
    """rclpy.init arguments: the user's --ros-args plus our options as parameter overrides."""
    out = [NODE_NAME, *getattr(args, "ros_args", [])]
    extra: list[str] = []
    if args.params_file:
        extra += ["--params-file", args.params_file]
    for key in ("calibration", "cameras", "model", "device"):
        value = getattr(args, key)
        if value:
            extra += ["-p", f"{key}:={value}"]
    return out + (["--ros-args", *extra] if extra else [])


def spin(factory: Callable[[], Any], args: argparse.Namespace, label: str) -> int:
    """rclpy.init, build the node, spin until Ctrl-C / SIGTERM / shutdown; 2 on a setup error.
    The node's `close()` (stop its stage threads) runs before `destroy_node()`.

    A signal shuts the context down at once, also while a callback runs: one that publishes
    after that (the /diagnostics timer) raises RCLError "publisher's context is invalid" out
    of rclpy.spin. An error raised once the context is down is part of the shutdown, not a
    failure of the node (exit status 0); before that it goes on to the caller."""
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
    except Exception:
        if node is None or rclpy.ok():
            raise
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return status
