"""The names of the graph: node, world frame and a camera's default topics, one rule each for
the nodes, the fake cameras, `make-bag`, `replay`, `video` and `live`."""

from __future__ import annotations

NODE_NAME = "light3dpose"  # the single and the fusion node's name: results on /light3dpose/...
WORLD_FRAME = "world"  # the frame of every result (nodes, replay)


def camera_namespace(camera: str) -> str:
    """The topic namespace of a camera without configured topics: its name, made a valid ROS
    name token (`cam_` in front of a leading digit, characters other than ASCII letters, digits
    and `_` to `_`)."""
    token = "".join(c if (c.isascii() and c.isalnum()) or c == "_" else "_" for c in camera)
    return f"cam_{token}" if not token or token[0].isdigit() else token


def camera_topics(camera: str, compressed: bool) -> tuple[str, str]:
    """(image topic, CameraInfo topic) of a camera without configured topics:
    `/<namespace>/image_raw` (+ `/compressed`, image_transport's name) and
    `/<namespace>/camera_info`."""
    ns = camera_namespace(camera)
    return f"/{ns}/image_raw" + ("/compressed" if compressed else ""), f"/{ns}/camera_info"


def maps_topics(camera: str) -> tuple[str, str]:
    """(maps, maps_info) topics of a camera's view node without configured ones."""
    ns = camera_namespace(camera)
    return f"/{ns}/maps", f"/{ns}/maps_info"
