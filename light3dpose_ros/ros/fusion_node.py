"""`light3dpose fusion_node` / `ros2 run light3dpose fusion_node`: N view nodes' maps -> skeletons.

The scene half of the split pipeline (docs/split.md): subscribes per camera to the maps and
maps_info topics of a `light3dpose view_node` (defaults `/<camera namespace>/maps` and
`.../maps_info`), decodes them into `ViewMaps` (intrinsics from maps_info, extrinsics from the
calibration file), matches the cameras with the same approximate-time synchronizer as the single
node, and runs the Estimator's volumetric half (`Estimator.fuse`: unprojection, V2V, decoder,
tracker) in the worker thread on the newest set.

It publishes exactly what the single node publishes, with the same builders: `~/markers`,
`~/poses` and `/diagnostics`; its default node name is the single node's (`light3dpose`), so its
outputs are `/light3dpose/markers` and `/light3dpose/poses` and it takes the same params file.
It is the single node (`ros/node.py`) with the image front end swapped for the maps: parameters,
thresholds, the detection space -> grid mapping, synchronizer, worker, throttled rejects and
counters are that node's own code.
"""
from __future__ import annotations

import argparse
import time
from collections import OrderedDict
from typing import Any

from sensor_msgs.msg import CameraInfo

from ..geometry import Camera
from ..mapcodec import COMPRESSIONS
from ..sync import SyncSet
from .convert import stamp_to_ns
from .mapmsg import msgs_to_view_maps
from .node import (NODE_NAME, Light3DPoseNode, NodeSetupError, Settings, _as_list,
                   add_arguments as node_arguments, spin)
from .view_node import default_maps_topics

ACCEPTS_ROS_ARGS = True

FUSION_PARAMETERS: dict[str, tuple[Any, str]] = {
    "maps_topics": ("", "maps topic per camera, same order as cameras; empty = "
                        "/<camera namespace>/maps"),
    "maps_info_topics": ("", "maps_info topic per camera; empty = /<camera namespace>/maps_info"),
    "maps_compression": ("png", "what the view nodes send: png (CompressedImage) or raw (Image)"),
}
INFO_RING = 16   # maps_info messages kept per camera, to pair each maps message by its stamp


class FusionNode(Light3DPoseNode):
    """View maps of N cameras in, the single node's outputs out (see the module docstring)."""

    USES_2D_STAGE = False   # maps in: the 2D network is never loaded here

    def __init__(self, node_name: str = NODE_NAME) -> None:
        self._infos: dict[str, OrderedDict[int, CameraInfo]] = {}
        self._waiting: dict[str, tuple[int, str, Any, float]] = {}   # maps before their info
        super().__init__(node_name)

    # --- set-up (called by the single node's __init__, before any subscription) ---------------
    def _cameras(self, s: Settings) -> tuple[dict[str, Camera], dict[str, tuple[str, str]]]:
        extra = self._declare_extra(FUSION_PARAMETERS, lists=("maps_topics", "maps_info_topics"))
        compression = str(extra["maps_compression"])
        if compression not in COMPRESSIONS:
            raise NodeSetupError(f"fusion_node: parameter 'maps_compression': expected one of "
                                 f"{COMPRESSIONS}, got {compression!r}")
        s.compressed = compression == "png"   # the single node then subscribes CompressedImage
        maps_topics = [str(t) for t in _as_list(extra["maps_topics"], "maps_topics")]
        info_topics = [str(t) for t in _as_list(extra["maps_info_topics"], "maps_info_topics")]
        cameras, _ = super()._cameras(s)
        wanted = s.cameras or list(self.calibration.cameras)
        for key, given in (("maps_topics", maps_topics), ("maps_info_topics", info_topics)):
            if given and len(given) != len(wanted):
                raise NodeSetupError(f"parameter {key!r}: {len(given)} topics for {len(wanted)} "
                                     f"cameras {wanted}")
        topics: dict[str, tuple[str, str]] = {}
        for i, name in enumerate(wanted):
            if name in cameras:
                maps_topic, info_topic = default_maps_topics(name)
                topics[name] = (maps_topics[i] if maps_topics else maps_topic,
                                info_topics[i] if info_topics else info_topic)
                self._infos[name] = OrderedDict()
        return cameras, topics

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
            super()._info_callback(name, topic, msg)
        waiting = self._waiting.get(name)
        if waiting is not None and waiting[0] == stamp:
            del self._waiting[name]
            self._accept(name, *waiting, info=msg)

    def _image_callback(self, name: str, topic: str, msg: Any) -> None:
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

    def _accept(self, name: str, stamp: int, topic: str, msg: Any, received: float,
                info: CameraInfo | None) -> None:
        """Decode a maps message (info None: the camera's newest) into the synchronizer."""
        ring = self._infos[name]
        if info is None:
            if not ring:
                self._reject(topic, "maps_info", f"no maps_info received for camera {name!r}")
                return
            info = ring[next(reversed(ring))]
        camera = self.file_cameras[name]
        self._add_input(name, topic, msg, received,
                        lambda: msgs_to_view_maps(msg, info, camera), "maps")

    # --- the worker thread --------------------------------------------------------------------
    def _process(self, sync_set: SyncSet, updates: dict[str, Camera]) -> None:
        from ..estimator import EstimatorError
        view_maps = {name: maps for name, (maps, _) in sync_set.items.items()}
        last_in = max(received for _, received in sync_set.items.values())
        t0 = time.monotonic()
        try:
            people = self.estimator.fuse(view_maps, sync_set.stamp_ns)
        except EstimatorError as exc:   # e.g. view nodes with different map sizes
            self._reject("fusion", "maps_set", str(exc))
            return
        t1 = time.monotonic()
        self._publish(people, sync_set.stamp_ns)
        self._record_set(sync_set, last_in, t1 - t0, len(people))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    node_arguments(parser)
    parser.epilog = (parser.epilog or "") + "; fusion_node also: " + ", ".join(FUSION_PARAMETERS)


def run(args: argparse.Namespace) -> int:
    return spin(FusionNode, args, "fusion_node")
