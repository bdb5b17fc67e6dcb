"""`light3dpose fusion_node` / `ros2 run light3dpose fusion_node`: N view nodes' maps -> skeletons.

The scene half of the split pipeline (docs/split.md): subscribes per camera to the maps and
maps_info topics of a `light3dpose view_node` (defaults `/<camera namespace>/maps` and
`.../maps_info`), decodes them into `ViewMaps` (intrinsics from maps_info, extrinsics from the
calibration file), matches the cameras with the same approximate-time synchronizer as the single
node, and runs the Estimator's volumetric half (`Estimator.fuse`: unprojection, V2V, decoder,
tracker) in the worker thread on the newest set.

It publishes exactly what the single node publishes, with the same builders: `~/markers`,
`~/poses`, `~/skeletons` and `/diagnostics`; its default node name is the single node's
(`light3dpose`), so its outputs are `/light3dpose/markers`, `/light3dpose/poses` and
`/light3dpose/skeletons` and it takes the same params file.
Like the single node it is a thin shell over `node_core.core.NodeCore`, with the same parameter
groups for the volumetric half (thresholds, the detection space -> grid rule, tracker, result
topics) and the same input, synchronizer, throttled rejects and counters (`ros/common.py`).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from functools import partial
from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import CameraInfo

from ..msgs.maps import msgs_to_view_maps
from ..msgs.names import NODE_NAME, maps_topics
from ..msgs.stamps import stamp_to_ns
from ..node_core.halves import FuseHalf
from ..node_core.stages import Job, Stage
from .common import (
    CameraInfoWatch,
    NodeSetupError,
    ResultPublisher,
    convert_input,
    load_rig,
    make_core,
    node_command,
    node_estimator,
    read_parameters,
    subscribe,
)
from .mapmsg import maps_message_type
from .params import FusionSettings, Table, declarations

ACCEPTS_ROS_ARGS = True
PARAMETERS: Table = declarations(FusionSettings)
INFO_RING = 16  # maps_info messages kept per camera, to pair each maps message by its stamp


class FusionNode(Node):
    """View maps of N cameras in, the single node's outputs out (see the module docstring)."""

    def __init__(self, node_name: str = NODE_NAME) -> None:
        super().__init__(node_name)
        self.settings = s = read_parameters(self, PARAMETERS, FusionSettings)
        log = self.get_logger()
        rig = load_rig(s, log)
        for key, given in (("maps_topics", s.maps_topics), ("maps_info_topics", s.maps_info_topics)):
            if given and len(given) != len(rig.wanted):
                raise NodeSetupError(
                    f"parameter {key!r}: {len(given)} topics for {len(rig.wanted)} cameras {rig.wanted}"
                )
        topics: dict[str, tuple[str, str]] = {}
        for i, name in enumerate(rig.wanted):
            if name in rig.cameras:
                maps_topic, info_topic = maps_topics(name)
                topics[name] = (
                    s.maps_topics[i] if s.maps_topics else maps_topic,
                    s.maps_info_topics[i] if s.maps_info_topics else info_topic,
                )
        self.estimator = node_estimator(s, rig, log)
        self.fuse_half = FuseHalf(self.estimator, s.track_timeout > 0, log.info)
        self.file_cameras = rig.cameras
        self.publish = ResultPublisher(self, s)
        self.core = make_core(self, rig, s, [Stage("fuse", self._fuse)])
        self._watch = CameraInfoWatch(self.core, rig.cameras, s.calibration, log)
        self._infos: dict[str, OrderedDict[int, CameraInfo]] = {n: OrderedDict() for n in topics}
        self._waiting: dict[str, tuple[int, str, Any, float]] = {}  # maps before their info
        maps_type = maps_message_type(s.maps_compression)
        for name, (maps_topic, info_topic) in topics.items():
            subscribe(self, maps_topic, maps_type, partial(self._maps_callback, name, maps_topic), name)
            subscribe(self, info_topic, CameraInfo, partial(self._info_callback, name, info_topic), name)
            log.info(f"camera {name}: {maps_type.__name__} on {maps_topic}, CameraInfo on {info_topic}")
        self.core.start()
        log.info(f"{self.publish.describe()}; min cameras {self.core.min_cameras} of {len(rig.cameras)}")

    # --- callbacks (executor thread) ----------------------------------------------------------
    # A maps message and its maps_info travel on two topics, so either may come first. Each maps
    # message is decoded with the maps_info of its own stamp; one that arrives before it waits
    # (one per camera) until it comes, or until the camera's next maps message, which then
    # sends it on with the newest maps_info (the view node's codec settings are constant).
    def _info_callback(self, name: str, topic: str, msg: CameraInfo) -> None:
        """Keep the newest maps_info messages by stamp; release a maps message waiting for it;
        warn (throttled) where the intrinsics disagree with the calibration file."""
        stamp = stamp_to_ns(msg.header.stamp)
        ring = self._infos[name]
        ring[stamp] = msg
        while len(ring) > INFO_RING:
            ring.popitem(last=False)
        if self.settings.use_camera_info:
            self._watch(name, topic, msg)
        waiting = self._waiting.get(name)
        if waiting is not None and waiting[0] == stamp:
            del self._waiting[name]
            self._accept(name, *waiting, info=msg)

    def _maps_callback(self, name: str, topic: str, msg: Any) -> None:
        """A maps message: pair it with its maps_info (see above), then `_accept` it."""
        received = time.monotonic()
        stamp = stamp_to_ns(msg.header.stamp)
        info = self._infos[name].get(stamp)
        if info is not None:
            self._accept(name, stamp, topic, msg, received, info=info)
            return
        older = self._waiting.get(name)
        self._waiting[name] = (stamp, topic, msg, received)
        if older is not None:
            self._accept(name, *older, info=None)

    def _accept(
        self, name: str, stamp: int, topic: str, msg: Any, received: float, info: CameraInfo | None
    ) -> None:
        """Decode a maps message (info None: the camera's newest) into the core."""
        ring = self._infos[name]
        if info is None:
            if not ring:
                self.core.reject(topic, "maps_info", f"no maps_info received for camera {name!r}")
                return
            info = ring[next(reversed(ring))]
        camera = self.file_cameras[name]
        convert_input(
            self.core, name, topic, stamp, received, lambda: msgs_to_view_maps(msg, info, camera), "maps"
        )

    # --- the stage (its own thread) -----------------------------------------------------------
    def _fuse(self, job: Job) -> Job | None:
        from ..estimator import EstimatorError

        view_maps = {name: maps for name, (maps, _) in job.sync_set.items.items()}
        try:
            people = self.fuse_half(job, view_maps)
        except EstimatorError as exc:  # e.g. view nodes with different map sizes
            self.core.reject("fusion", "maps_set", str(exc))
            return None
        self.publish(people, job.stamp_ns, len(view_maps))
        job.people = len(people)
        return job

    def close(self) -> None:
        self.core.close()


add_arguments, run = node_command(FusionNode, PARAMETERS, "fusion_node")
