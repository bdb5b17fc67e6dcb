"""`light3dpose node` / `ros2 run light3dpose node`: N cameras in, 3D skeletons out, one process.

Subscribes per camera to an Image (or CompressedImage) and a CameraInfo topic with
`qos_profile_sensor_data`; matches the images with the approximate-time synchronizer; runs the
Estimator on the newest synchronized set in worker threads (older unprocessed sets are dropped
and counted, so memory stays bounded and the output never lags behind): with `pipelined` (the
default) the 2D stage (`Estimator.views`) of the next set overlaps the volumetric half
(`Estimator.fuse`) of the current one, each in its own thread with its own share of the CPU
threads; results leave in stamp order. Publishes

- `~/markers` visualization_msgs/MarkerArray (per person: joints, limbs, id label; DELETEALL when
  people vanish), `~/poses` geometry_msgs/PoseArray (all joints, CMU14 order per person),
  `~/skeletons` light3dpose_msgs/Skeleton3DArray (ids, joints, joint scores and sources; off,
  said once, where that package is not built: ros/skeleton_topic.py), all stamped with the
  synchronized set's stamp (its newest image) in the world frame `frame_id`;
- `/diagnostics` diagnostic_msgs/DiagnosticArray at `stats_period`: fps, latency (last image in
  -> skeletons out), both stages' times, and a counter for every drop and every rejected input.

Intrinsics come from CameraInfo (extrinsics always from the calibration file); a CameraInfo that
disagrees with the file is warned about. Bad input never stops the node: each kind of problem
is counted and warned about at most once per `warn_interval` per topic.
`light3dpose replay` writes the same Skeleton3DArray messages to bags.

Parameters (`params.NodeSettings`: defaults and descriptions; config/node.yaml is written from
it) are declared up front and read once; list-valued ones accept a YAML list or a
comma-separated string. The node is a thin shell over `node_core.core.NodeCore` (see there how
to add a publisher or a warning).
"""

from __future__ import annotations

from functools import partial

from rclpy.node import Node
from sensor_msgs.msg import CameraInfo

from ..msgs.names import NODE_NAME
from ..node_core.halves import FuseHalf, views_half
from ..node_core.stages import Job, estimate_stages
from .common import (
    CameraInfoWatch,
    ImageSubscriptions,
    NodeSetupError,
    ResultPublisher,
    image_input,
    load_rig,
    make_core,
    node_command,
    node_estimator,
    read_parameters,
    ros_arguments,
    subscribe,
)
from .params import NodeSettings, Table, declarations

ACCEPTS_ROS_ARGS = True
__all__ = [
    "PARAMETERS",
    "Light3DPoseNode",
    "NodeSetupError",
    "add_arguments",
    "ros_arguments",
    "run",
]

PARAMETERS: Table = declarations(NodeSettings)


class Light3DPoseNode(Node):
    """The single-process node (see the module docstring)."""

    def __init__(self, node_name: str = NODE_NAME) -> None:
        super().__init__(node_name)
        self.settings = s = read_parameters(self, PARAMETERS, NodeSettings)
        log = self.get_logger()
        rig = load_rig(s, log)
        self.estimator = node_estimator(s, rig, log)
        self.fuse_half = FuseHalf(self.estimator, s.track_timeout > 0, log.info)
        self.publish = ResultPublisher(self, s)
        stages, (views_threads, fuse_threads) = estimate_stages(s.pipelined, self._views, self._fuse)
        self.core = make_core(self, rig, s, stages)
        watch = CameraInfoWatch(self.core, rig.cameras, s.calibration, log)
        images = ImageSubscriptions(self)  # follows the type each topic is published with
        for name, (image_topic, info_topic) in rig.topics.items():
            image_type = images.add(
                name, image_topic, s.compressed, partial(image_input, self.core, name, image_topic)
            )
            if s.use_camera_info:
                subscribe(self, info_topic, CameraInfo, partial(watch, name, info_topic), name)
            log.info(f"camera {name}: {image_type} on {image_topic}, CameraInfo on {info_topic}")
        self.core.start()
        log.info(
            f"{self.publish.describe()}; min cameras {self.core.min_cameras} of "
            f"{len(rig.cameras)}; "
            + (
                f"pipelined: 2D stage ({views_threads} threads) beside the volumetric half ({fuse_threads})"
                if s.pipelined
                else "not pipelined"
            )
        )

    # --- the stages (their own threads) -------------------------------------------------------
    def _views(self, job: Job) -> Job | None:
        images, job.data = views_half(self.core, self.estimator, job)
        return job if images else None

    def _fuse(self, job: Job) -> Job:
        people = self.fuse_half(job, job.data)
        self.publish(people, job.stamp_ns, len(job.data))
        job.people = len(people)
        return job

    def close(self) -> None:
        """Stop the stage threads (called before destroy_node)."""
        self.core.close()


# cli.py's entry points: run returns when the node is shut down (Ctrl-C, SIGTERM, rclpy shutdown)
add_arguments, run = node_command(Light3DPoseNode, PARAMETERS, "node")
