"""Which bag topics carry which camera: from the calibration file, else by matching names."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from ..calib.rig import Calibration
from ..msgs.names import camera_namespace
from .msgtypes import CAMERA_INFO, IMAGE, IMAGE_TYPES
from .reader import BagError


@dataclass(frozen=True)
class CameraTopics:
    camera: str
    image: str
    image_type: str  # sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage
    info: str | None  # CameraInfo topic, None = intrinsics from the calibration file


def _listing(topics: Mapping[str, str]) -> str:
    return "\n".join(f"  {t} ({topics[t]})" for t in sorted(topics)) or "  (no topics)"


def _mentions(topic: str, name: str) -> bool:
    """`name` appears in `topic` as a whole token (not inside a longer alphanumeric run)."""
    for token in {name, camera_namespace(name)}:
        if re.search(rf"(?<![A-Za-z0-9]){re.escape(token)}(?![A-Za-z0-9])", topic):
            return True
    return False


def find_camera_topics(
    bag_topics: Mapping[str, str],
    cameras: Sequence[str],
    calibration: Calibration | None = None,
    source: str = "bag",
) -> dict[str, CameraTopics]:
    """Image (+ CameraInfo) topic of every camera; a BagError names the bag's topics if not found.

    The calibration's `image_topic` may name the raw topic while the bag holds its
    image_transport `/compressed` sibling; both are accepted.
    """
    calib_images = calibration.image_topics if calibration else {}
    calib_infos = calibration.camera_info_topics if calibration else {}
    where = f" (from {calibration.source})" if calibration and calibration.source else ""
    images = {t: m for t, m in bag_topics.items() if m in IMAGE_TYPES}
    infos = [t for t, m in bag_topics.items() if m == CAMERA_INFO]
    out: dict[str, CameraTopics] = {}
    for cam in cameras:
        if cam in calib_images:
            wanted = calib_images[cam]
            options = [t for t in (wanted, wanted.rstrip("/") + "/compressed") if t in images]
            if not options:
                raise BagError(
                    f"{source}: camera {cam!r}: image topic {wanted!r}{where} is not in "
                    f"the bag (as Image or CompressedImage); its topics are:\n"
                    f"{_listing(bag_topics)}"
                )
            image = options[0]
        else:
            options = sorted(t for t in images if _mentions(t, cam))
            if len(options) > 1:  # a raw and a compressed stream of the camera: take the raw one
                raw = [t for t in options if images[t] == IMAGE]
                options = raw if len(raw) == 1 else options
            if len(options) != 1:
                found = "no image topic" if not options else f"several image topics {options}"
                raise BagError(
                    f"{source}: camera {cam!r}: {found} mentions the camera name; set "
                    f"image_topic in the calibration file. The bag's topics are:\n"
                    f"{_listing(bag_topics)}"
                )
            image = options[0]
        if cam in calib_infos:
            info: str | None = calib_infos[cam]
            if info not in infos:
                raise BagError(
                    f"{source}: camera {cam!r}: camera_info topic {info!r}{where} is "
                    f"not in the bag (as CameraInfo); its topics are:\n"
                    f"{_listing(bag_topics)}"
                )
        else:
            cands = [t for t in infos if _mentions(t, cam)]
            # the CameraInfo topic sharing the longest namespace with the image topic
            info = max(cands, key=lambda t: (len(_common_prefix(t, image)), t), default=None)
        out[cam] = CameraTopics(cam, image, images[image], info)
    used = [t.image for t in out.values()]
    if len(set(used)) != len(used):
        raise BagError(
            f"{source}: several cameras map to the same image topic: { {c: t.image for c, t in out.items()} }"
        )
    return out


def _common_prefix(a: str, b: str) -> str:
    n = 0
    for x, y in zip(a.split("/"), b.split("/")):
        if x != y:
            break
        n += 1
    return "/".join(a.split("/")[:n])


__all__ = ["CameraTopics", "find_camera_topics"]
