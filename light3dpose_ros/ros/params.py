"""The nodes' parameters: one settings dataclass per node, whose fields are its parameters.

Each field is the one source of a parameter's name, type, default, description and accepted
values: a config key takes all of these from config.py (`same_as`), a node-only one is written
here (`param`). `declarations(cls)` gives the ROS declarations (a list field is declared as ""
and takes a YAML list or a comma-separated string); the node reads them once and builds its
settings with `settings(cls, values)`, where the one config loader (`config.from_dict`) checks
types and ranges. `config/node.yaml` is written from `NodeSettings` (`python -m
light3dpose_ros.ros.params`). No rclpy import here.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from ..config import (
    ConfigError,
    DecodeConfig,
    EstimatorConfig,
    Range,
    SyncConfig,
    TrackerConfig,
    Views2DConfig,
    check,
    default_of,
    from_dict,
    param,
    same_as,
    share_file,
    yaml_value,
)
from ..mapcodec import COMPRESSIONS
from ..msgs.names import NODE_NAME, WORLD_FRAME
from ..node_core.throttle import WARN_INTERVAL

T = TypeVar("T")
Table = dict[str, tuple[Any, str]]  # name -> (declared default, description)
SOURCE = "node parameters"  # the source named by a ConfigError
POSE_ARRAY_MISSING = ("skip", "nan")  # pose_array_missing values (a float NaN = "nan")


@dataclass
class InputSettings:
    """Calibration, cameras, their topics; synchronizer; diagnostics and warnings."""

    calibration: str = param("", "calibration file (our YAML, Panoptic or VoxelPose JSON); required")
    cameras: list[str] = param([], "camera names to use (list or comma-separated); empty = all in the file")
    image_topics: list[str] = param(
        [],
        "image topic per camera, same order; empty = the file's image_topic or "
        "/<camera>/image_raw (+ /compressed when compressed; a camera name starting with a digit "
        "gets cam_ in front: /cam_00_03/image_raw)",
    )
    camera_info_topics: list[str] = param(
        [], "CameraInfo topic per camera; empty = the file's or /<camera>/camera_info"
    )
    compressed: bool = param(
        False,
        "subscribe to sensor_msgs/CompressedImage (JPEG/PNG) instead "
        "of Image (topics ending in /compressed always are; a topic "
        "published as the other type is followed, with a warning)",
    )
    use_camera_info: bool = param(True, "intrinsics from CameraInfo (else the calibration file's)")
    min_cameras: int = same_as(SyncConfig, "min_cameras")
    queue_size: int = same_as(SyncConfig, "queue_size")
    slop: float = same_as(SyncConfig, "slop")
    max_rate: float = param(0.0, "at most this many sets per second are processed (0 = as fast as possible)")
    stats_period: float = param(1.0, "seconds between diagnostics messages", bounds=Range(0, low_open=True))
    warn_interval: float = param(
        WARN_INTERVAL, "a kind of warning repeats at most once per this many seconds per topic"
    )


@dataclass
class ModelSettings:
    """The Estimator's source: config file, model, device, precision."""

    config: str = param("", "optional light3dpose config YAML for keys these parameters do not cover")
    model: str = same_as(EstimatorConfig, "model")
    device: str = same_as(EstimatorConfig, "device")
    precision: str = same_as(EstimatorConfig, "precision")
    backend: str = same_as(EstimatorConfig, "backend")
    speed: str = same_as(EstimatorConfig, "speed")


@dataclass
class Views2DSettings:
    """The 2D stage's input size."""

    input_width: int = same_as(Views2DConfig, "input_width")
    input_height: int = same_as(Views2DConfig, "input_height")


@dataclass
class FuseSettings:
    """The volumetric half: detection space, decoder thresholds, tracker; the result topics."""

    space_center: list[float] = param(
        [], "centre of the detection space [x, y, z] m; empty = the file's space or the config grid"
    )
    space_size: list[float] = param(
        [], "size of the detection space [sx, sy, sz] m; empty = the file's space or the config grid"
    )
    peak_threshold: float = same_as(DecodeConfig, "peak_threshold")
    paf_threshold: float = same_as(DecodeConfig, "paf_threshold")
    min_joints: int = same_as(DecodeConfig, "min_joints")
    refine: bool = same_as(DecodeConfig, "refine")
    tracking: bool = same_as(TrackerConfig, "enabled")
    track_timeout: float = param(
        0.0,
        "seconds a track lives without a match; 0 = auto: the "
        "config's (1 s), raised to 3x the time between results when "
        "these come slower (else no track lives long enough to be "
        "confirmed)",
    )
    frame_id: str = param(WORLD_FRAME, "world frame of the outputs")
    marker_lifetime: float = param(
        2.0,
        "seconds a marker stays without a refresh (0 = forever); "
        "longer than the time between results, or markers flicker",
    )
    pose_array_missing: str = param(
        "skip", "missing joints in PoseArray: skip, or nan (14 per person)", choices=POSE_ARRAY_MISSING
    )

    def __post_init__(self) -> None:
        for key in ("space_center", "space_size"):
            value = getattr(self, key)
            if len(value) not in (0, 3):
                raise ConfigError(f"{SOURCE}: key {key!r}: expected 3 numbers, got {value!r}")


@dataclass
class NodeSettings(FuseSettings, Views2DSettings, ModelSettings, InputSettings):
    """The single node's parameters (ros/node.py)."""

    pipelined: bool = param(
        True,
        "the 2D stage of the next set runs while the volumetric half "
        "of the current one does (two threads); false = one after the other",
    )


@dataclass
class ViewSettings(Views2DSettings, ModelSettings, InputSettings):
    """The view node's parameters (ros/view_node.py): one camera's 2D stage, no model."""

    UNDECLARED: ClassVar[tuple[str, ...]] = ("model",)  # kept at its default, not declared

    maps_topic: str = param("", "topic of the maps; empty = /<camera namespace>/maps")
    maps_info_topic: str = param("", "topic of their CameraInfo; empty = /<camera namespace>/maps_info")
    maps_heat_bits: int = param(
        12, "quantization depth of the heatmaps, 8..16 bits (8 can change marginal detections; docs/split.md)"
    )
    maps_paf_bits: int = param(8, "quantization depth of the PAFs, 8..16 bits")
    maps_compression: str = param(
        "png", "png (sensor_msgs/CompressedImage) or raw (sensor_msgs/Image)", choices=COMPRESSIONS
    )


@dataclass
class FusionSettings(FuseSettings, ModelSettings, InputSettings):
    """The fusion node's parameters (ros/fusion_node.py): maps in, no images."""

    UNDECLARED: ClassVar[tuple[str, ...]] = ("image_topics", "camera_info_topics", "compressed")

    maps_topics: list[str] = param(
        [], "maps topic per camera, same order as cameras; empty = /<camera namespace>/maps"
    )
    maps_info_topics: list[str] = param(
        [], "maps_info topic per camera; empty = /<camera namespace>/maps_info"
    )
    maps_compression: str = param(
        "png", "what the view nodes send: png (CompressedImage) or raw (Image)", choices=COMPRESSIONS
    )


def _declared(cls: Any) -> list[dataclasses.Field]:
    return [f for f in dataclasses.fields(cls) if f.name not in getattr(cls, "UNDECLARED", ())]


def declarations(cls: Any) -> Table:
    """The ROS parameters of settings class `cls`: name -> (default, description); a list
    parameter is declared as "" (an empty list has no ROS type)."""
    out: Table = {}
    for f in _declared(cls):
        default = default_of(cls, f.name)
        out[f.name] = ("" if isinstance(default, list) else default, f.metadata["help"])
    return out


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
    hints = typing.get_type_hints(cls)
    v = dict(values)
    for key, value in values.items():
        if typing.get_origin(hints.get(key)) is list:
            items = as_list(value)
            if isinstance(items, list):  # names such as 00_03 read as numbers; "0, 0, 1.2"
                items = [str(x) if hints[key] == list[str] else _number(x) for x in items]
            v[key] = items
    missing = v.get("pose_array_missing")
    if isinstance(missing, float) and math.isnan(missing):
        v["pose_array_missing"] = "nan"  # YAML reads an unquoted nan as a float NaN
    elif "pose_array_missing" in v:
        check(cls, "pose_array_missing", missing, SOURCE)
    return from_dict(cls, v, SOURCE)


def estimator_config(
    m: ModelSettings, views2d: Views2DSettings | None = None, fuse: FuseSettings | None = None
) -> Any:
    """The EstimatorConfig of a node: `m.config` (or the defaults) with the parameters on top
    (the grid is placed on the detection space by the Estimator: `placement`). ConfigError
    names the file and key."""
    from ..config import Config, load_config

    cfg = load_config(m.config).estimator if m.config else Config().estimator
    cfg.device, cfg.precision, cfg.model = m.device, m.precision, m.model
    cfg.backend, cfg.speed = m.backend, m.speed
    if views2d is not None and (views2d.input_width or views2d.input_height):
        cfg.views2d.input_width, cfg.views2d.input_height = (views2d.input_width, views2d.input_height)
    if fuse is not None:
        cfg.decode.peak_threshold, cfg.decode.paf_threshold = (fuse.peak_threshold, fuse.paf_threshold)
        cfg.decode.min_joints = fuse.min_joints
        cfg.decode.refine = fuse.refine
        cfg.tracker.enabled = fuse.tracking
        if fuse.track_timeout > 0:
            cfg.tracker.max_missed_seconds = fuse.track_timeout
    return cfg


def placement(fuse: FuseSettings, space: Any) -> dict[str, Any]:
    """The Estimator's detection-space arguments: the parameters', else the calibration's
    `space` (model/voxels.grid_for_space, with the model's divisor)."""
    return {"space": space, "space_center": fuse.space_center or None, "space_size": fuse.space_size or None}


NODE_YAML_HEADER = f"""\
# Parameters of the {NODE_NAME} node (`ros2 run light3dpose node --ros-args --params-file node.yaml`,
# `light3dpose node --params-file node.yaml`). These are the defaults the node declares; change
# what you need. Parameters given as "" for a list accept a YAML list or a comma-separated string.
# Outputs: ~/markers (visualization_msgs/MarkerArray), ~/poses (geometry_msgs/PoseArray),
# /diagnostics (fps, latency, drops) -- with the default node name: /{NODE_NAME}/markers, ...
# Written from light3dpose_ros/ros/params.py by `python -m light3dpose_ros.ros.params`.
{NODE_NAME}:
  ros__parameters:
"""


def node_yaml() -> str:
    """The text of config/node.yaml: the single node's parameters with their defaults."""
    lines = [
        f"    {text}"
        for name, (default, help_) in declarations(NodeSettings).items()
        for text in (f"# {help_}", f"{name}: {yaml_value(default)}")
    ]
    return NODE_YAML_HEADER + "\n".join(lines) + "\n"


if __name__ == "__main__":  # rewrite config/node.yaml (or the file given) from NodeSettings
    Path(sys.argv[1] if len(sys.argv) > 1 else share_file("config/node.yaml")).write_text(node_yaml())
