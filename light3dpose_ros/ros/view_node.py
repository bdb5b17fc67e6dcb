"""`light3dpose view_node` / `ros2 run light3dpose view_node`: one camera's 2D stage -> maps.

The camera-side half of the split pipeline (docs/split.md): subscribes to one camera's Image (or
CompressedImage) and CameraInfo, runs the Estimator's 2D half (`Estimator.views`) in a worker
thread on the newest frame, and publishes per frame, with the image's stamp and frame id,

- `maps_topic` (default `/<camera namespace>/maps`): the 40 map channels quantized to
  `maps_heat_bits` / `maps_paf_bits` and stored as a PNG (sensor_msgs/CompressedImage) or raw
  (sensor_msgs/Image),
- `maps_info_topic` (default `/<camera namespace>/maps_info`): sensor_msgs/CameraInfo with the
  intrinsics used and the map affine + quantization packed in r and p (`mapcodec.MapMeta`).

`light3dpose fusion_node` gathers these from N view nodes. Like the single node it is a thin
shell over `node_core.core.NodeCore` with the same input parameters, conversions, throttled rejects,
diagnostics and counters (`ros/common.py`), so one params file with the `/**:` wildcard
configures every node of a rig (parameters a node does not declare are ignored); the
volumetric half is never loaded here (`Estimator(..., volumetric=False)`).
"""

from __future__ import annotations

import time
from typing import Any

from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from ..mapcodec import MapCodec, MapCodecError
from ..msgs.names import maps_topics
from ..node_core.halves import usable_images
from ..node_core.stages import Job, Stage
from .common import (
    CameraInfoWatch,
    ImageSubscriptions,
    NodeSetupError,
    image_input,
    load_rig,
    make_core,
    node_command,
    node_estimator,
    read_parameters,
    subscribe,
)
from .mapmsg import maps_message_type, view_maps_to_msgs
from .params import Table, ViewSettings, declarations

ACCEPTS_ROS_ARGS = True
NODE_NAME = "light3dpose_view"
PARAMETERS: Table = declarations(ViewSettings)


class ViewNode(Node):
    """One camera in, its compact 2D maps out (see the module docstring)."""

    def __init__(self, node_name: str = NODE_NAME) -> None:
        super().__init__(node_name)
        self.settings = s = read_parameters(self, PARAMETERS, ViewSettings)
        log = self.get_logger()
        if len(s.cameras) != 1:
            raise NodeSetupError(
                f"view_node: parameter 'cameras' must name exactly one camera, "
                f"got {s.cameras or 'none (all of the file)'}"
            )
        rig = load_rig(s, log)
        self.camera = next(iter(rig.cameras))
        try:
            self.codec = MapCodec(
                heat_bits=s.maps_heat_bits, paf_bits=s.maps_paf_bits, compression=s.maps_compression
            )
        except (MapCodecError, TypeError, ValueError) as exc:
            raise NodeSetupError(f"view_node: parameters maps_*: {exc}") from exc
        self.estimator = est = node_estimator(s, rig, log)
        maps_topic, info_topic = maps_topics(self.camera)
        self.maps_pub = self.create_publisher(
            maps_message_type(self.codec.compression), s.maps_topic or maps_topic, qos_profile_sensor_data
        )
        self.info_pub = self.create_publisher(
            CameraInfo, s.maps_info_topic or info_topic, qos_profile_sensor_data
        )
        self._frame_id = self.camera
        self.core = make_core(self, rig, s, [Stage("views", self._views)])
        watch = CameraInfoWatch(self.core, rig.cameras, s.calibration, log)
        image_topic, camera_info_topic = rig.topics[self.camera]

        def image_callback(decode: Any, msg: Image | CompressedImage) -> None:
            self._frame_id = str(msg.header.frame_id) or self.camera
            image_input(self.core, self.camera, image_topic, decode, msg)

        image_type = ImageSubscriptions(self).add(self.camera, image_topic, s.compressed, image_callback)
        if s.use_camera_info:
            subscribe(
                self,
                camera_info_topic,
                CameraInfo,
                lambda msg: watch(self.camera, camera_info_topic, msg),
                self.camera,
            )
        log.info(f"camera {self.camera}: {image_type} on {image_topic}, CameraInfo on {camera_info_topic}")
        self.core.start()
        v2d = est.cfg.views2d  # as the speed profile resolved it
        log.info(
            f"2D stage: {v2d.backbone} {v2d.input_width}x{v2d.input_height} "
            f"({est.speed.input_why}), {v2d.stages or 'all'} stages, on {est.device}, "
            f"{est.precision}"
        )
        log.info(
            f"camera {self.camera}: publishing maps on {self.maps_pub.topic_name} "
            f"({self.codec.heat_bits} bit heatmaps, {self.codec.paf_bits} bit PAFs, "
            f"{self.codec.compression}) and {self.info_pub.topic_name}"
        )

    def _views(self, job: Job) -> Job | None:
        """The stage (its own thread): 2D maps of the frame, encoded and published."""
        images = usable_images(self.core, self.estimator, job)
        if not images:
            return None
        ((name, bgr),) = images.items()
        t0 = time.perf_counter()
        maps = self.estimator.views({name: bgr}, job.stamp_ns)[name]
        msg, info, clipped = view_maps_to_msgs(maps, self.codec, job.stamp_ns, self._frame_id)
        job.times["views"] = time.perf_counter() - t0
        if clipped:
            self.core.count("maps_clipped_values", clipped)
            self.core.warn(
                ("maps", "clipped"),
                f"{self.maps_pub.topic_name}: {clipped} map values outside the "
                f"codec's range were clipped (heat {self.codec.heat_range}, "
                f"PAF {self.codec.paf_range})",
            )
        self.info_pub.publish(info)  # first, so the fusion node has it when the maps arrive
        self.maps_pub.publish(msg)
        self.core.count("maps_bytes", len(msg.data))
        return job

    def close(self) -> None:
        self.core.close()


add_arguments, run = node_command(ViewNode, PARAMETERS, "view_node")
