"""The nodes' parameters: declared tables (ROS side) and typed settings (checked by config.py).

Each node declares the groups it uses (`INPUT`, `VIEWS2D`, `FUSE`, its own) with their defaults
and descriptions, reads them once, and builds its settings dataclass with `settings(cls,
values)`: list parameters accept a YAML list or a comma-separated string; types are checked by
the one config loader (`config.from_dict`), ranges by each dataclass. No rclpy import here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, TypeVar

from ..config import ConfigError, from_dict
from ..msgs.names import WORLD_FRAME
from ..node_core import WARN_INTERVAL

T = TypeVar("T")
Table = dict[str, tuple[Any, str]]   # name -> (default, description); "" for a list = empty

INPUT: Table = {
    "calibration": ("", "calibration file (our YAML, Panoptic or VoxelPose JSON); required"),
    "cameras": ("", "camera names to use (list or comma-separated); empty = all in the file"),
    "image_topics": ("", "image topic per camera, same order; empty = the file's image_topic or "
                         "/<camera>/image_raw (+ /compressed when compressed; a camera name "
                         "starting with a digit gets cam_ in front: /cam_00_03/image_raw)"),
    "camera_info_topics": ("", "CameraInfo topic per camera; empty = the file's or "
                               "/<camera>/camera_info"),
    "compressed": (False, "subscribe to sensor_msgs/CompressedImage (JPEG/PNG) instead of Image "
                   "(topics ending in /compressed always are; a topic published as the other "
                   "type is followed, with a warning)"),
    "use_camera_info": (True, "intrinsics from CameraInfo (else the calibration file's)"),
}
MODEL: Table = {
    "config": ("", "optional light3dpose config YAML for keys these parameters do not cover"),
    "model": ("", "volumetric checkpoint; empty = the shipped model; 'identity' = untrained vote"),
    "device": ("cpu", "cpu, cuda, cuda:1, ..."),
    "precision": ("auto", "auto (bf16 on CUDA / CPUs with AMX or AVX-512 BF16), fp32, bf16"),
    "backend": ("auto", "runs the 2D net + V2V: auto (OpenVINO on CPUs, torch on CUDA), torch, "
                        "openvino, onnxruntime"),
    "speed": ("auto", "auto (full on CUDA / CPUs with AMX, else balanced), full, balanced, fast "
                      "(int8 V2V; opt-in): 2D input size and stages, V2V precision"),
}
VIEWS2D: Table = {
    "input_width": (0, "2D network input width in pixels (multiple of 8); 0 = from speed"),
    "input_height": (0, "2D network input height in pixels (multiple of 8); 0 = from speed"),
}
FUSE: Table = {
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
}
SYNC: Table = {
    "min_cameras": (0, "sets with at least this many cameras are processed; 0 = all cameras"),
    "queue_size": (10, "synchronizer queue per camera (messages)"),
    "slop": (0.05, "synchronizer: max stamp spread within a set (seconds)"),
}
RESULTS: Table = {
    "frame_id": (WORLD_FRAME, "world frame of the outputs"),
}
RUN: Table = {
    "max_rate": (0.0, "at most this many sets per second are processed (0 = as fast as possible)"),
}
MARKERS: Table = {
    "marker_lifetime": (2.0, "seconds a marker stays without a refresh (0 = forever); longer "
                             "than the time between results, or markers flicker"),
    "pose_array_missing": ("skip", "missing joints in PoseArray: skip, or nan (14 per person)"),
}
REPORT: Table = {
    "stats_period": (1.0, "seconds between diagnostics messages"),
    "warn_interval": (WARN_INTERVAL, "a kind of warning repeats at most once per this many "
                                     "seconds per topic"),
}
POSE_ARRAY_MISSING = ("skip", "nan")   # pose_array_missing values (a float NaN = "nan")
LIST_PARAMETERS = ("cameras", "image_topics", "camera_info_topics", "space_center", "space_size",
                   "maps_topics", "maps_info_topics")


def _check(ok: bool, key: str, expected: str, value: Any) -> None:
    if not ok:
        raise ConfigError(f"parameter {key!r}: expected {expected}, got {value!r}")


@dataclass
class InputSettings:
    """Calibration, cameras, their topics; synchronizer; diagnostics and warnings."""

    calibration: str = ""
    cameras: list[str] = field(default_factory=list)
    image_topics: list[str] = field(default_factory=list)
    camera_info_topics: list[str] = field(default_factory=list)
    compressed: bool = False
    use_camera_info: bool = True
    min_cameras: int = 0
    queue_size: int = 10
    slop: float = 0.05
    max_rate: float = 0.0
    stats_period: float = 1.0
    warn_interval: float = WARN_INTERVAL

    def __post_init__(self) -> None:
        _check(self.queue_size >= 1, "queue_size", ">= 1", self.queue_size)
        _check(self.slop > 0, "slop", "> 0", self.slop)
        _check(self.stats_period > 0, "stats_period", "> 0", self.stats_period)
        _check(self.min_cameras >= 0, "min_cameras", ">= 0", self.min_cameras)


@dataclass
class ModelSettings:
    """The Estimator's source: config file, model, device, precision."""

    config: str = ""
    model: str = ""
    device: str = "cpu"
    precision: str = "auto"
    backend: str = "auto"
    speed: str = "auto"


@dataclass
class Views2DSettings:
    """The 2D stage's input size."""

    input_width: int = 0
    input_height: int = 0

    def __post_init__(self) -> None:
        for key in ("input_width", "input_height"):
            _check(getattr(self, key) >= 0, key, ">= 0 (0 = from speed)", getattr(self, key))


@dataclass
class FuseSettings:
    """The volumetric half: detection space, decoder thresholds, tracker; the result topics."""

    space_center: list[float] = field(default_factory=list)
    space_size: list[float] = field(default_factory=list)
    peak_threshold: float = 0.3
    paf_threshold: float = 0.2
    min_joints: int = 8
    refine: bool = True
    tracking: bool = True
    track_timeout: float = 0.0
    frame_id: str = WORLD_FRAME
    marker_lifetime: float = 2.0
    pose_array_missing: str = "skip"

    def __post_init__(self) -> None:
        for key in ("space_center", "space_size"):
            value = getattr(self, key)
            _check(len(value) in (0, 3), key, "3 numbers", value)
        _check(self.pose_array_missing in POSE_ARRAY_MISSING, "pose_array_missing",
               " or ".join(POSE_ARRAY_MISSING), self.pose_array_missing)


def as_list(value: Any) -> Any:
    """A comma/space-separated string as a list ("" = empty); other values as they are."""
    if isinstance(value, str):
        return [v for v in value.replace(",", " ").split() if v]
    if isinstance(value, tuple):
        return list(value)
    return value


def _number(text: Any) -> Any:
    """A number written as a string, as a float; anything else as it is (the loader judges)."""
    if isinstance(text, str):
        try:
            return float(text)
        except ValueError:
            return text
    return text


def settings(cls: type[T], values: dict[str, Any]) -> T:
    """Parameter values (as ROS gives them) -> `cls`; ConfigError names the parameter."""
    v = {k: as_list(x) if k in LIST_PARAMETERS else x for k, x in values.items()}
    for key in ("cameras", "image_topics", "camera_info_topics", "maps_topics",
                "maps_info_topics"):
        if isinstance(v.get(key), list):
            v[key] = [str(x) for x in v[key]]    # camera names such as 00_03 read as numbers
    for key in ("space_center", "space_size"):
        if isinstance(v.get(key), list):
            v[key] = [_number(x) for x in v[key]]   # "0, 0, 1.2" as well as [0, 0, 1.2]
    missing = v.get("pose_array_missing")
    if isinstance(missing, float) and math.isnan(missing):
        v["pose_array_missing"] = "nan"          # YAML reads an unquoted nan as a float NaN
    elif "pose_array_missing" in v:
        _check(isinstance(missing, str), "pose_array_missing", " or ".join(POSE_ARRAY_MISSING),
               missing)
    return from_dict(cls, v, "node parameters")


def estimator_config(m: ModelSettings, views2d: Views2DSettings | None = None,
                     fuse: FuseSettings | None = None) -> Any:
    """The EstimatorConfig of a node: `m.config` (or the defaults) with the parameters on top
    (the grid is placed on the detection space by the Estimator: `placement`). ConfigError
    names the file and key."""
    from ..config import Config, load_config
    cfg = load_config(m.config).estimator if m.config else Config().estimator
    cfg.device, cfg.precision, cfg.model = m.device, m.precision, m.model
    cfg.backend, cfg.speed = m.backend, m.speed
    if views2d is not None and (views2d.input_width or views2d.input_height):
        cfg.views2d.input_width, cfg.views2d.input_height = (views2d.input_width,
                                                             views2d.input_height)
    if fuse is not None:
        cfg.decode.peak_threshold, cfg.decode.paf_threshold = (fuse.peak_threshold,
                                                               fuse.paf_threshold)
        cfg.decode.min_joints = fuse.min_joints
        cfg.decode.refine = fuse.refine
        cfg.tracker.enabled = fuse.tracking
        if fuse.track_timeout > 0:
            cfg.tracker.max_missed_seconds = fuse.track_timeout
    return cfg


def placement(fuse: FuseSettings, space: Any) -> dict[str, Any]:
    """The Estimator's detection-space arguments: the parameters', else the calibration's
    `space` (model/voxels.grid_for_space, with the model's divisor)."""
    return {"space": space, "space_center": fuse.space_center or None,
            "space_size": fuse.space_size or None}
