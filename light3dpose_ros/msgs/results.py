"""Result messages: MarkerArray (rviz / Foxglove), PoseArray, Skeleton3DArray.

The builders never import a message package themselves: they take a `make(msgtype, **fields)`
factory, so the live node builds rclpy messages (`ros.messages.rclpy_factory()`) and the bag
tools build rosbags messages (`factory.rosbags_factory(typestore)`) with the same code, and the
two serialize to the same CDR bytes. Skeleton3DArray (msg_defs/, built into the
light3dpose_msgs package) is the typed output for downstream nodes: live where that package is
importable, and in every bag.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..layout import CMU14_LIMBS, person_color
from ..types import Skeleton3D
from .factory import Make
from .stamps import NS_PER_S, header, time_msg

MSG_PACKAGE = "light3dpose_msgs"  # the package name our msg_defs are registered under in bags
JOINTS, LIMBS, LABEL = 0, 1, 2  # marker ids within a person's namespace
SPHERE_LIST, LINE_LIST, TEXT_VIEW_FACING, DELETEALL = 7, 5, 9, 3
ADD = 0


# --- small pieces -------------------------------------------------------------------------------
def _point(make: Make, p: np.ndarray) -> Any:
    return make("geometry_msgs/msg/Point", x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _pose(make: Make, p: np.ndarray) -> Any:
    return make(
        "geometry_msgs/msg/Pose",
        position=_point(make, p),
        orientation=make("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0),
    )


def _color(make: Make, rgb: Sequence[float], alpha: float = 1.0) -> Any:
    return make("std_msgs/msg/ColorRGBA", r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=float(alpha))


def _person_key(skeleton: Skeleton3D, index: int) -> int:
    """Track id when tracked, else the skeleton's index in this frame."""
    return skeleton.id if skeleton.id >= 0 else index


# --- builders -----------------------------------------------------------------------------------
@dataclass
class MarkerStyle:
    joint_diameter: float = 0.06  # metres
    limb_width: float = 0.025  # metres
    label_height: float = 0.12  # metres (0 = no id label)
    lifetime: float = 0.5  # seconds a marker stays without a refresh (0 = forever)


class SkeletonMarkers:
    """Builds one MarkerArray per frame: per person (namespace `person_<id>`, colour of the id) a
    SPHERE_LIST of joints, a LINE_LIST of limbs and an id label. When a namespace that was shown
    last frame is gone, the array starts with a DELETEALL, so vanished people disappear at once
    (the lifetime covers a node that stops publishing)."""

    def __init__(self, make: Make, frame_id: str, style: MarkerStyle | None = None) -> None:
        self.make, self.frame_id = make, frame_id
        self.style = style or MarkerStyle()
        self._shown: set[str] = set()

    def reset(self) -> None:
        self._shown = set()

    def build(self, skeletons: Sequence[Skeleton3D], stamp_ns: int) -> Any:
        make, style = self.make, self.style
        lifetime = time_msg(make, round(style.lifetime * NS_PER_S), "builtin_interfaces/msg/Duration")
        common = dict(
            header=header(make, stamp_ns, self.frame_id),
            pose=_pose(make, np.zeros(3)),
            action=ADD,
            frame_locked=False,
            lifetime=lifetime,
        )
        markers: list[Any] = []
        shown: set[str] = set()
        for index, skel in enumerate(skeletons):
            key = _person_key(skel, index)
            ns = f"person_{key}"
            shown.add(ns)
            color = _color(make, person_color(key))
            valid = skel.valid
            joints = [_point(make, p) for p, ok in zip(skel.joints, valid) if ok]
            limbs = [
                _point(make, skel.joints[j]) for a, b in CMU14_LIMBS if valid[a] and valid[b] for j in (a, b)
            ]
            d, w = style.joint_diameter, style.limb_width
            markers.append(
                make(
                    "visualization_msgs/msg/Marker",
                    ns=ns,
                    id=JOINTS,
                    type=SPHERE_LIST,
                    points=joints,
                    color=color,
                    scale=make("geometry_msgs/msg/Vector3", x=d, y=d, z=d),
                    **common,
                )
            )
            markers.append(
                make(
                    "visualization_msgs/msg/Marker",
                    ns=ns,
                    id=LIMBS,
                    type=LINE_LIST,
                    points=limbs,
                    color=color,
                    scale=make("geometry_msgs/msg/Vector3", x=w, y=0.0, z=0.0),
                    **common,
                )
            )
            if style.label_height > 0 and valid.any():
                top = skel.joints[valid][np.argmax(skel.joints[valid][:, 2])] + [0, 0, 0.15]
                label = dict(common, pose=_pose(make, top))
                markers.append(
                    make(
                        "visualization_msgs/msg/Marker",
                        ns=ns,
                        id=LABEL,
                        type=TEXT_VIEW_FACING,
                        text=str(key),
                        color=color,
                        scale=make("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=style.label_height),
                        **label,
                    )
                )
        if self._shown - shown:
            markers.insert(
                0,
                make(
                    "visualization_msgs/msg/Marker",
                    header=common["header"],
                    ns="",
                    id=0,
                    action=DELETEALL,
                    pose=common["pose"],
                ),
            )
        self._shown = shown
        return make("visualization_msgs/msg/MarkerArray", markers=markers)


def pose_array(
    make: Make, skeletons: Sequence[Skeleton3D], stamp_ns: int, frame_id: str, missing: str = "skip"
) -> Any:
    """geometry_msgs/PoseArray of all joints of all people, CMU14 order per person.

    missing="skip" leaves missing joints out (rviz rejects a whole PoseArray holding a NaN);
    missing="nan" keeps 14 poses per person (pose 14 k + j = person k's joint j), NaN where missing.
    """
    if missing not in ("skip", "nan"):
        raise ValueError(f"pose_array: missing must be 'skip' or 'nan', got {missing!r}")
    poses = [_pose(make, p) for s in skeletons for p, ok in zip(s.joints, s.valid) if ok or missing == "nan"]
    return make("geometry_msgs/msg/PoseArray", header=header(make, stamp_ns, frame_id), poses=poses)


SOURCE_MISSING, SOURCE_VIEWS, SOURCE_VOLUME, SOURCE_TRACKER = 0, 1, 2, 3  # Skeleton3D.msg


def joint_sources(skeleton: Skeleton3D) -> np.ndarray:
    """(J,) uint8 Skeleton3D.SOURCE_* per joint, from the decoder's and the tracker's `extra`."""
    valid = skeleton.valid
    src = np.where(valid, SOURCE_VIEWS, SOURCE_MISSING).astype(np.uint8)
    src[[j for j in skeleton.extra.get("volume_joints", ()) if valid[j]]] = SOURCE_VOLUME
    held = range(len(src)) if skeleton.extra.get("coasted") else skeleton.extra.get("filled_joints", ())
    src[[j for j in held if valid[j]]] = SOURCE_TRACKER
    return src


def skeleton_array(
    make: Make,
    skeletons: Sequence[Skeleton3D],
    stamp_ns: int,
    frame_id: str,
    package: str = MSG_PACKAGE,
    num_cameras: int = 0,
) -> Any:
    """Skeleton3DArray (msg_defs/): every person with id, score, layout, coasted flag, joints
    (NaN = missing), joint scores (0 = missing) and joint sources; `num_cameras` = the views
    of the set. The same code for rclpy (live) and rosbags (bags) factories."""
    people = [
        make(
            f"{package}/msg/Skeleton3D",
            id=int(s.id),
            score=float(s.score),
            layout=s.layout,
            coasted=bool(s.extra.get("coasted", False)),
            joints=[_point(make, p) for p in s.joints],
            joint_scores=np.where(s.valid, s.joint_scores, 0.0).astype(np.float32),
            joint_sources=joint_sources(s),
        )
        for s in skeletons
    ]
    return make(
        f"{package}/msg/Skeleton3DArray",
        header=header(make, stamp_ns, frame_id),
        num_cameras=int(num_cameras),
        skeletons=people,
    )


def skeletons_from_array(msg: Any) -> list[Skeleton3D]:
    """Skeleton3DArray message (any backend) -> Skeleton3D list, for reading results back."""
    out = []
    for s in msg.skeletons:
        joints = np.array([[p.x, p.y, p.z] for p in s.joints], dtype=np.float64)
        out.append(
            Skeleton3D(
                joints,
                np.asarray(s.joint_scores, np.float64),
                float(s.score),
                int(s.id),
                str(s.layout),
                {"coasted": bool(s.coasted), "joint_sources": [int(v) for v in s.joint_sources]},
            )
        )
    return out
