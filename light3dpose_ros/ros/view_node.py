"""`light3dpose view_node` / `ros2 run light3dpose view_node`: one camera's 2D stage -> maps.

The camera-side half of the split pipeline (docs/split.md): subscribes to one camera's Image (or
CompressedImage) and CameraInfo, runs the Estimator's 2D half (`Estimator.views`) in a worker
thread on the newest frame, and publishes per frame, with the image's stamp and frame id,

- `maps_topic` (default `/<camera namespace>/maps`): the 40 map channels quantized to
  `maps_heat_bits` / `maps_paf_bits` and stored as a PNG (sensor_msgs/CompressedImage) or raw
  (sensor_msgs/Image),
- `maps_info_topic` (default `/<camera namespace>/maps_info`): sensor_msgs/CameraInfo with the
  intrinsics used and the map affine + quantization packed in r and p (`mapcodec.MapMeta`).

`light3dpose fusion_node` gathers these from N view nodes. The node is the single node
(`ros/node.py`) with another inside: the same parameters (so one params file, with the `/**:`
wildcard, configures every node of a rig), the same input conversion and throttled rejects, the
same worker, diagnostics and counters; the volumetric half is never loaded here.
"""
from __future__ import annotations

import argparse
import time
from typing import Any

from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo

from ..geometry import Camera
from ..mapcodec import MapCodec, MapCodecError
from ..sync import SyncSet
from .mapmsg import maps_message_type, view_maps_to_msgs
from .node import (Light3DPoseNode, NodeSetupError, Settings, add_arguments as node_arguments,
                   default_namespace, spin)

ACCEPTS_ROS_ARGS = True
NODE_NAME = "light3dpose_view"

VIEW_PARAMETERS: dict[str, tuple[Any, str]] = {
    "maps_topic": ("", "topic of the maps; empty = /<camera namespace>/maps"),
    "maps_info_topic": ("", "topic of their CameraInfo; empty = /<camera namespace>/maps_info"),
    "maps_heat_bits": (12, "quantization depth of the heatmaps, 8..16 bits (8 can change "
                           "marginal detections; docs/split.md)"),
    "maps_paf_bits": (8, "quantization depth of the PAFs, 8..16 bits"),
    "maps_compression": ("png", "png (sensor_msgs/CompressedImage) or raw (sensor_msgs/Image)"),
}


def default_maps_topics(camera: str) -> tuple[str, str]:
    """The maps + maps_info topics of a camera without configured ones."""
    ns = default_namespace(camera)
    return f"/{ns}/maps", f"/{ns}/maps_info"


class _SetupLog:
    """The node's logger during the single node's set-up, without its lines about the volumetric
    half and the result topics, which a view node does not have."""

    SKIP = ("Estimator: ", "publishing ")

    def __init__(self, logger: Any) -> None:
        self.logger = logger

    def info(self, message: str, **kwargs: Any) -> Any:
        if not message.startswith(self.SKIP):
            return self.logger.info(message, **kwargs)
        return None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.logger, name)


class ViewNode(Light3DPoseNode):
    """One camera in, its compact 2D maps out (see the module docstring)."""

    def __init__(self, node_name: str = NODE_NAME) -> None:
        super().__init__(node_name)
        self.log = self.log.logger   # set-up is over: the single node's lines are filtered no more
        # The single node's result publishers have nothing to carry here.
        for pub in (self.markers_pub, self.poses_pub):
            self.destroy_publisher(pub)
        est = self.estimator
        self.log.info(f"2D stage: {est.cfg.views2d.backbone} {est.cfg.views2d.input_width}x"
                      f"{est.cfg.views2d.input_height} on {est.device}, {est.precision}")
        self.log.info(f"camera {self.camera}: publishing maps on {self.maps_pub.topic_name} "
                      f"({self.codec.heat_bits} bit heatmaps, {self.codec.paf_bits} bit PAFs, "
                      f"{self.codec.compression}) and "
                      f"{self.info_pub.topic_name}")

    # --- set-up (called by the single node's __init__, before any subscription) ---------------
    def _cameras(self, s: Settings) -> tuple[dict[str, Camera], dict[str, tuple[str, str]]]:
        self.log = _SetupLog(self.log)
        extra = self._declare_extra(VIEW_PARAMETERS)
        if len(s.cameras) != 1:
            raise NodeSetupError(f"view_node: parameter 'cameras' must name exactly one camera, "
                                 f"got {s.cameras or 'none (all of the file)'}")
        cameras, topics = super()._cameras(s)
        self.camera = next(iter(cameras))
        try:
            self.codec = MapCodec(heat_bits=int(extra["maps_heat_bits"]),
                                  paf_bits=int(extra["maps_paf_bits"]),
                                  compression=str(extra["maps_compression"]))
        except (MapCodecError, TypeError, ValueError) as exc:
            raise NodeSetupError(f"view_node: parameters maps_*: {exc}") \
                from exc
        maps_topic, info_topic = default_maps_topics(self.camera)
        self.maps_pub = self.create_publisher(maps_message_type(self.codec.compression),
                                              extra["maps_topic"] or maps_topic,
                                              qos_profile_sensor_data)
        self.info_pub = self.create_publisher(CameraInfo, extra["maps_info_topic"] or info_topic,
                                              qos_profile_sensor_data)
        self._frame_id = self.camera
        return cameras, topics

    def _estimator(self, s: Settings) -> Any:
        """The Estimator with the untrained vote net: only its 2D half ever runs here, so no
        volumetric checkpoint is needed; the 2D weights load now, not on the first frame."""
        from ..estimator import IDENTITY_MODEL
        model, s.model = s.model, IDENTITY_MODEL
        try:
            return super()._estimator(s)   # builds the 2D stage (USES_2D_STAGE)
        finally:
            s.model = model

    # --- callbacks ----------------------------------------------------------------------------
    def _image_callback(self, name: str, topic: str, msg: Any) -> None:
        self._frame_id = str(msg.header.frame_id) or self.camera
        super()._image_callback(name, topic, msg)

    def _process(self, sync_set: SyncSet, updates: dict[str, Camera]) -> None:
        usable = self._usable_images(sync_set, updates)
        if not usable:
            return
        (name, (bgr, last_in)), = usable.items()
        t0 = time.monotonic()
        maps = self.estimator.views({name: bgr}, sync_set.stamp_ns)[name]
        msg, info, clipped = view_maps_to_msgs(maps, self.codec, sync_set.stamp_ns,
                                               self._frame_id)
        infer_s = time.monotonic() - t0
        if clipped:
            self._count("maps_clipped_values", clipped)
            if self.throttle(("maps", "clipped")) is not None:
                self.log.warning(f"{self.maps_pub.topic_name}: {clipped} map values outside the "
                                 f"codec's range were clipped (heat {self.codec.heat_range}, "
                                 f"PAF {self.codec.paf_range})")
        self.info_pub.publish(info)   # first, so the fusion node has it when the maps arrive
        self.maps_pub.publish(msg)
        self._count("maps_bytes", len(msg.data))
        self._record_set(sync_set, last_in, infer_s, 0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    node_arguments(parser)
    parser.epilog = (parser.epilog or "") + "; view_node also: " + ", ".join(VIEW_PARAMETERS)


def run(args: argparse.Namespace) -> int:
    return spin(ViewNode, args, "view_node")
