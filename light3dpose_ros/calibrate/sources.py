"""Where calibration images come from: per-camera folders (make-bag's layout) or a bag.

Folders: `DIR/<cam>/<cam>_<frame>.<ext>` (or `DIR/<cam>/<frame>.<ext>`); the same frame key in
two folders is the same instant. Bags: every Image / CompressedImage topic is a camera (its
name from the topic, `/<cam>/image_raw` -> `<cam>`), grouped into instants by our
approximate-time synchronizer (partial sets kept: a board is rarely seen by every camera).
Each image is handed to `visit(camera, frame, image)` as it is read; nothing is kept.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from ..calib.rig import Calibration

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
SYNC_SLOP_S = 0.02  # images of one instant: stamps within 20 ms
Visit = Callable[[str, str, np.ndarray], None]


class SourceError(ValueError):
    """Images that cannot be read (the message names the folder, file or topic)."""


@dataclass
class FolderImages:
    """The image files of every camera folder, by frame key."""

    root: Path
    files: dict[str, dict[str, Path]] = field(default_factory=dict)  # camera -> frame -> file

    @property
    def cameras(self) -> list[str]:
        return list(self.files)

    @property
    def frames(self) -> list[str]:
        return frame_key_sort({k for per in self.files.values() for k in per})

    def count(self) -> int:
        return sum(len(v) for v in self.files.values())

    def read(self, visit: Visit, progress: bool = True) -> None:
        from tqdm import tqdm

        jobs = [(c, f, p) for c, per in self.files.items() for f, p in per.items()]
        for cam, frame, path in tqdm(jobs, desc="detect", unit="img", disable=not progress):
            img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise SourceError(f"{path}: not an image OpenCV can read")
            visit(cam, frame, img)


def scan_folders(root: str | Path, cameras: Sequence[str] | None = None) -> FolderImages:
    """The `<cam>/<cam>_<frame>.<ext>` files under `root`."""
    root = Path(root)
    if not root.is_dir():
        raise SourceError(
            f"--images {root}: not a directory (expected one folder of images per "
            "camera: <cam>/<cam>_<frame>.png)"
        )
    names = (
        list(cameras)
        if cameras
        else sorted(
            p.name
            for p in root.iterdir()
            if p.is_dir()
            and not p.name.startswith(".")
            and any(f.suffix.lower() in IMAGE_SUFFIXES for f in p.iterdir())
        )
    )
    if not names:
        raise SourceError(
            f"--images {root}: no camera folders with images ({', '.join(IMAGE_SUFFIXES)}) inside"
        )
    out = FolderImages(root)
    for cam in names:
        folder = root / cam
        if not folder.is_dir():
            raise SourceError(f"camera {cam!r}: no folder {folder}")
        per: dict[str, Path] = {}
        for f in sorted(folder.iterdir()):
            if f.suffix.lower() in IMAGE_SUFFIXES:
                key = f.stem[len(cam) + 1 :] if f.stem.startswith(cam + "_") else f.stem
                if key in per:
                    raise SourceError(f"camera {cam!r}: frame {key!r} twice ({per[key].name}, {f.name})")
                per[key] = f
        if not per:
            raise SourceError(f"camera {cam!r}: no images in {folder}")
        out.files[cam] = per
    return out


def camera_of_topic(topic: str) -> str:
    """'/cam0/image_raw/compressed' -> 'cam0' (the first name of the topic)."""
    parts = [p for p in topic.split("/") if p]
    return parts[0] if parts else topic


@dataclass
class BagImages:
    """The image topics of a bag, one camera each."""

    path: Path
    topics: dict[str, str]  # camera -> topic
    msgtypes: dict[str, str]  # topic -> msgtype
    counts: dict[str, int]

    @property
    def cameras(self) -> list[str]:
        return list(self.topics)

    def count(self) -> int:
        return sum(self.counts.values())

    def read(self, visit: Visit, progress: bool = True, grey: bool = True) -> list[str]:
        """Visit the images set by set (frame key = the set's index, 6 digits; grey, or BGR
        with grey=False); returns the frame keys."""
        from tqdm import tqdm

        from ..bags.msgtypes import deserialize
        from ..bags.reader import BagReader
        from ..bags.replay import decode_image
        from ..msgs.stamps import stamp_to_ns
        from ..sync import ApproximateTimeSynchronizer, SyncSet

        frames: list[str] = []

        def on_set(s: SyncSet) -> None:
            key = f"{len(frames):06d}"
            frames.append(key)
            for cam, (msgtype, msg) in s.items.items():
                bgr = decode_image(msg, msgtype)
                visit(cam, key, cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY) if grey else bgr)

        sync = ApproximateTimeSynchronizer(
            self.cameras, queue_size=30, slop=SYNC_SLOP_S, min_cameras=1, callback=on_set
        )
        by_topic = {t: c for c, t in self.topics.items()}
        with BagReader(self.path) as reader:
            bar = tqdm(
                reader.messages(list(by_topic)),
                total=self.count(),
                desc="detect",
                unit="img",
                disable=not progress,
            )
            for raw in bar:
                try:
                    msg = deserialize(raw.data, self.msgtypes[raw.topic])
                    sync.add(
                        by_topic[raw.topic], stamp_to_ns(msg.header.stamp), (self.msgtypes[raw.topic], msg)
                    )
                except (ValueError, KeyError, AttributeError) as exc:
                    raise SourceError(
                        f"{self.path}: {raw.topic}: unreadable message at t = "
                        f"{raw.log_time_ns / 1e9:.6f} s: {exc}"
                    ) from exc
            sync.flush()
        return frames


def scan_bag(
    path: str | Path, cameras: Sequence[str] | None = None, calibration: Calibration | None = None
) -> BagImages:
    """The bag's image topics; with a calibration, its cameras' topics (found as replay finds
    them: the file's image_topic, else a topic naming the camera)."""
    from ..bags.msgtypes import IMAGE, IMAGE_TYPES
    from ..bags.reader import BagReader
    from ..bags.topics import find_camera_topics

    with BagReader(path) as reader:
        if calibration is not None:
            found = find_camera_topics(reader.topics, list(calibration.cameras), calibration, str(path))
            return BagImages(
                Path(path),
                {c: t.image for c, t in found.items()},
                {t.image: t.image_type for t in found.values()},
                {c: reader.counts.get(t.image, 0) for c, t in found.items()},
            )
        images = {t: m for t, m in reader.topics.items() if m in IMAGE_TYPES}
        topics: dict[str, str] = {}
        for topic in sorted(images, key=lambda t: (images[t] != IMAGE, t)):  # raw before compressed
            topics.setdefault(camera_of_topic(topic), topic)
        if cameras:
            missing = [c for c in cameras if c not in topics]
            if missing:
                raise SourceError(
                    f"{path}: no image topic for camera(s) {missing}; the bag has:\n"
                    f"{reader.describe_topics()}"
                )
            topics = {c: topics[c] for c in cameras}
        if not topics:
            raise SourceError(
                f"{path}: no Image or CompressedImage topic; the bag has:\n{reader.describe_topics()}"
            )
        return BagImages(
            Path(path),
            topics,
            {t: images[t] for t in topics.values()},
            {c: reader.counts.get(t, 0) for c, t in topics.items()},
        )


def frame_key_sort(keys: Iterable[str]) -> list[str]:
    """Frame keys in order: numbers by value, then the others by name."""
    return sorted(keys, key=lambda k: (int(k) if re.fullmatch(r"\d+", k) else float("inf"), k))
