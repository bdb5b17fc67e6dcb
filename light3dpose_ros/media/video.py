"""Video files as stamped frame streams: PyAV decoding, the file's own timestamps (PTS).

A frame's stamp is its PTS relative to the stream's start (the first frame of a file is at
0 s), plus the camera's offset: rig time = video time + offset. Videos started by hand are never
aligned; `--offset CAM=SECONDS` moves one camera onto the others' clock. Frames with a negative
rig time (before the rig's zero) are left out, as are those outside [start, end).
"""

from __future__ import annotations

import heapq
import logging
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

LOG = logging.getLogger(__name__)
VIDEO_SUFFIXES = (
    ".mp4",
    ".mkv",
    ".avi",
    ".mov",
    ".webm",
    ".m4v",
    ".mpg",
    ".mpeg",
    ".ts",
    ".mts",
    ".wmv",
    ".flv",
)


class MediaError(ValueError):
    """A video or camera that cannot be opened or read; the message names the camera and file."""


@dataclass
class Frame:
    """One decoded frame of one camera; `image()` converts to BGR on first use (frames that are
    skipped are never converted)."""

    camera: str
    index: int  # frame number in the file, from 0
    stamp_ns: int  # rig time (PTS + offset), nanoseconds
    source: Any = field(repr=False)  # av.VideoFrame or a BGR ndarray
    _bgr: np.ndarray | None = field(default=None, repr=False)

    def image(self) -> np.ndarray:
        if self._bgr is None:
            src = self.source
            self._bgr = src if isinstance(src, np.ndarray) else to_bgr(src)
            self.source = None
        return self._bgr


BT709, FULL_RANGE = 1, 2  # AVColorSpace / AVColorRange values (libavutil/pixfmt.h)


def to_bgr(frame: Any) -> np.ndarray:
    """A decoded frame as BGR uint8. Plain limited-range BT.601 yuv420p (what cameras and
    encoders mostly write when untagged) goes through OpenCV's exact conversion: swscale's
    default one (PyAV's and cv2.VideoCapture's) darkens by 1-3 grey levels; anything else
    through swscale, with the frame's own colour space."""
    import cv2

    if (
        frame.format.name == "yuv420p"
        and frame.width % 2 == 0
        and frame.height % 2 == 0
        and getattr(frame, "color_range", 0) != FULL_RANGE
        and getattr(frame, "colorspace", 0) != BT709
    ):
        return cv2.cvtColor(frame.to_ndarray(), cv2.COLOR_YUV2BGR_I420)
    return frame.to_ndarray(format="bgr24")


def parse_assignments(values: Sequence[str], what: str) -> dict[str, str]:
    """['cam0=a.mp4', ...] -> {'cam0': 'a.mp4'}; a malformed or repeated one is a MediaError."""
    out: dict[str, str] = {}
    for v in values:
        name, sep, rest = v.partition("=")
        if not sep or not name.strip() or not rest.strip():
            raise MediaError(f"{what} {v!r}: expected CAM=VALUE")
        if name.strip() in out:
            raise MediaError(f"{what}: camera {name.strip()!r} given twice")
        out[name.strip()] = rest.strip()
    return out


def videos_in(directory: Path, cameras: Iterable[str]) -> dict[str, Path]:
    """`DIR/<cam>.<ext>` for every calibration camera that has one (a camera with two files is
    an error: which one is meant?)."""
    if not directory.is_dir():
        raise MediaError(f"--videos {directory}: not a directory")
    found: dict[str, list[Path]] = {}
    for p in sorted(directory.iterdir()):
        if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:
            found.setdefault(p.stem, []).append(p)
    out = {}
    for cam in cameras:
        files = found.get(cam, [])
        if len(files) > 1:
            raise MediaError(
                f"--videos {directory}: camera {cam!r} has several files "
                f"({', '.join(f.name for f in files)}); keep one or use --video"
            )
        if files:
            out[cam] = files[0]
    if not out:
        names = sorted(found) or ["none"]
        raise MediaError(
            f"--videos {directory}: no video named after a calibration camera "
            f"(<camera>{{{','.join(VIDEO_SUFFIXES)}}}); calibration cameras: "
            f"{sorted(cameras)}; video files: {names[:20]}"
        )
    return out


def _ns(seconds: float) -> int:
    return int(round(seconds * 1e9))


class VideoFile:
    """Frames of the first video stream of `path`, stamped (module doc); `start_s`/`end_s`
    bound the rig time. Iterate it once; a file damaged part-way ends at the damage with one
    warning (the other cameras go on)."""

    def __init__(
        self,
        camera: str,
        path: str | Path,
        offset_s: float = 0.0,
        start_s: float = 0.0,
        end_s: float | None = None,
    ) -> None:
        import av

        self.camera, self.path = camera, Path(path)
        self.offset_ns, self.start_ns = _ns(offset_s), _ns(start_s)
        self.end_ns = None if end_s is None else _ns(end_s)
        if not self.path.is_file():
            raise MediaError(f"camera {camera}: {self.path}: no such video file")
        try:
            self._container = av.open(str(self.path))
        except (av.error.FFmpegError, OSError, ValueError) as exc:
            raise MediaError(f"camera {camera}: {self.path}: cannot open as a video ({exc})") from exc
        if not self._container.streams.video:
            self._container.close()
            raise MediaError(f"camera {camera}: {self.path}: no video stream in the file")
        self._stream = s = self._container.streams.video[0]
        s.thread_type = "AUTO"
        self.fps = float(s.average_rate or s.guessed_rate or 0.0)
        self.width, self.height = int(s.codec_context.width), int(s.codec_context.height)
        self.time_base = Fraction(s.time_base) if s.time_base else Fraction(1, 90000)
        self._t0 = s.start_time if s.start_time is not None else None
        self.decoded = 0

    def estimated_frames(self) -> int:
        """About how many frames fall in [start, end) (for a progress bar)."""
        s = self._stream
        total = s.frames
        if not total and s.duration and self.fps:
            total = int(float(s.duration * self.time_base) * self.fps)
        if not total and self._container.duration and self.fps:
            total = int(self._container.duration / 1e6 * self.fps)
        if not self.fps or not total:
            return int(total or 0)
        first = max(0.0, (self.start_ns - self.offset_ns) / 1e9)
        last = (
            total / self.fps
            if self.end_ns is None
            else min(total / self.fps, (self.end_ns - self.offset_ns) / 1e9)
        )
        return max(0, int(round((last - first) * self.fps)))

    def _seek(self) -> bool:
        """Jump near `start` (a keyframe before it) when it is far into the file; True if it
        did."""
        video_start = (self.start_ns - self.offset_ns) / 1e9
        if video_start < 2.0:
            return False
        target = int((video_start - 1.0) / self.time_base) + (self._t0 or 0)
        try:
            self._container.seek(target, stream=self._stream, backward=True, any_frame=False)
        except Exception as exc:  # an unseekable file: decode from the start instead
            LOG.info("camera %s: %s: cannot seek (%s); decoding from the start", self.camera, self.path, exc)
            return False
        return True

    def __iter__(self) -> Iterator[Frame]:
        import av

        seeked = self._seek()  # frame numbers then come from the timestamps
        step = Fraction(1) / Fraction(self.fps).limit_denominator(100000) if self.fps else Fraction(1, 30)
        last_t: Fraction | None = None
        index = -1
        try:
            for frame in self._container.decode(self._stream):
                index += 1
                if frame.pts is None:  # no timestamp: one frame period after the last
                    t = Fraction(0) if last_t is None else last_t + step
                else:
                    if self._t0 is None:
                        self._t0 = frame.pts
                    t = (frame.pts - self._t0) * self.time_base
                if last_t is not None and t <= last_t:
                    LOG.warning(
                        "camera %s: %s: frame %d's timestamp %.6f s is not after the "
                        "last one (%.6f s); frame left out",
                        self.camera,
                        self.path,
                        index,
                        float(t),
                        float(last_t),
                    )
                    continue
                last_t = t
                if seeked and self.fps:
                    index = int(round(float(t) * self.fps))
                stamp = int(round(t * 1_000_000_000)) + self.offset_ns
                if stamp < 0 or stamp < self.start_ns:
                    continue
                if self.end_ns is not None and stamp >= self.end_ns:
                    break
                self.decoded += 1
                yield Frame(self.camera, index, stamp, frame)
        except av.error.FFmpegError as exc:
            LOG.warning(
                "camera %s: %s: damaged after frame %d (%s); this camera ends there",
                self.camera,
                self.path,
                index,
                exc,
            )
        finally:
            self._container.close()

    def close(self) -> None:
        self._container.close()


def open_videos(
    videos: Mapping[str, str | Path],
    offsets: Mapping[str, float] | None = None,
    start_s: float = 0.0,
    end_s: float | None = None,
) -> dict[str, VideoFile]:
    """One VideoFile per camera (all closed again if one cannot be opened)."""
    offsets = offsets or {}
    out: dict[str, VideoFile] = {}
    try:
        for cam, path in videos.items():
            out[cam] = VideoFile(cam, path, offsets.get(cam, 0.0), start_s, end_s)
    except MediaError:
        for v in out.values():
            v.close()
        raise
    return out


def merged(sources: Iterable[Iterable[Frame]]) -> Iterator[Frame]:
    """Frames of all sources in stamp order (ties: source order), as a recording's log
    order would give them to the synchronizer."""
    return heapq.merge(*sources, key=lambda f: f.stamp_ns)
