"""Live frames without ROS: one grabbing thread per camera, frames stamped at grab time with the
system clock (`time.time_ns()`, as a ROS camera driver stamps them).

A source is a V4L2 device (`/dev/video0`, or its index `0`), a stream URL (rtsp://, http://,
https://, rtmp://, udp://, tcp://), read with OpenCV's FFmpeg backend, or a video file played
at its own rate (PyAV, paced to its PTS; `loop` starts it again at its end): what one tests
with before buying cameras. Files of one run share a time origin, so their k-th frames are
grabbed together, like a synchronized rig. A device or stream that fails or stops is reopened
after `retry_s` seconds (backing off to 4x while it fails); a file that ends (without `loop`) ends its camera.
"""

from __future__ import annotations

import contextlib
import logging
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from .video import MediaError, to_bgr

LOG = logging.getLogger(__name__)
URL_SCHEMES = ("rtsp", "rtsps", "http", "https", "rtmp", "udp", "tcp", "srt")
OnFrame = Callable[[str, int, np.ndarray], None]


@dataclass(frozen=True)
class SourceSpec:
    camera: str
    kind: str  # "device", "url" or "file"
    target: str | int  # device path or index, URL, file path

    def describe(self) -> str:
        return {"device": "V4L2 device", "url": "stream", "file": "video file"}[self.kind] + f" {self.target}"


def parse_source(camera: str, spec: str) -> SourceSpec:
    """CAM=SPEC's SPEC: a device index or /dev path, a URL, or an existing video file."""
    spec = spec.strip()
    if re.fullmatch(r"\d+", spec):
        return SourceSpec(camera, "device", int(spec))
    scheme = spec.split("://", 1)[0].lower() if "://" in spec else ""
    if scheme in URL_SCHEMES:
        return SourceSpec(camera, "url", spec)
    if scheme:
        raise MediaError(
            f"--source {camera}={spec}: unknown scheme {scheme}:// (expected {', '.join(URL_SCHEMES)})"
        )
    if spec.startswith("/dev/"):
        return SourceSpec(camera, "device", spec)
    if Path(spec).is_file():
        return SourceSpec(camera, "file", spec)
    raise MediaError(
        f"--source {camera}={spec}: not a device (/dev/videoN or N), a stream URL or an existing video file"
    )


class Grabber:
    """The grabbing thread of one source: `on_frame(camera, stamp_ns, bgr)` for every frame."""

    def __init__(
        self,
        spec: SourceSpec,
        on_frame: OnFrame,
        loop: bool = False,
        retry_s: float = 2.0,
        origin: float | None = None,
        size: tuple[int, int] | None = None,
    ) -> None:
        self.spec, self.on_frame, self.loop, self.retry_s = spec, on_frame, loop, retry_s
        self.size = size  # (width, height) asked of a device: the calibrated one
        self.origin = origin  # monotonic time of a file's first frame
        self.frames = 0
        self.last_frame: float | None = None  # monotonic time of the last frame
        self.error: str | None = None  # why the source is not delivering (last failure)
        self.ended = False  # a file at its end (no loop): nothing more to come
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"grab-{spec.camera}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 3.0) -> None:
        self._stop.set()
        self._thread.join(timeout)

    def _deliver(self, bgr: np.ndarray) -> None:
        stamp = time.time_ns()
        self.frames += 1
        self.last_frame = time.monotonic()
        self.error = None
        self.on_frame(self.spec.camera, stamp, bgr)

    def _run(self) -> None:
        try:
            if self.spec.kind == "file":
                self._play_file()
            else:
                self._capture()
        except Exception as exc:  # never let a camera take the process down: report it
            self.error = f"{type(exc).__name__}: {exc}"
            self.ended = True

    # --- devices and streams (OpenCV) ---------------------------------------------------------
    def _open_capture(self) -> Any:
        import os

        # FFmpeg's and OpenCV's own lines on every failed try would flood the terminal: the
        # camera's state is reported by the silent-camera warning instead
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
        import cv2

        with contextlib.suppress(AttributeError):  # an OpenCV build without the logging module
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
        target = self.spec.target
        api = cv2.CAP_V4L2 if self.spec.kind == "device" else cv2.CAP_FFMPEG
        cap = cv2.VideoCapture(target, api)
        if not cap.isOpened():
            cap.release()
            return None
        if self.spec.kind == "device" and self.size is not None:
            # a webcam starts at its default mode (often 640x480): ask for the calibrated size
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
        return cap

    def _capture(self) -> None:
        wait = self.retry_s
        while not self._stop.is_set():
            cap = self._open_capture()
            if cap is None:
                self.error = f"cannot open {self.spec.describe()}"
                self._stop.wait(wait)
                wait = min(4 * self.retry_s, wait * 1.5)  # back off to 4x retry_s
                continue
            wait = self.retry_s
            try:
                while not self._stop.is_set():
                    ok, bgr = cap.read()
                    if not ok or bgr is None:
                        self.error = f"{self.spec.describe()} stopped delivering"
                        break
                    self._deliver(bgr)
            finally:
                cap.release()
            self._stop.wait(self.retry_s)

    # --- files (PyAV, paced) ------------------------------------------------------------------
    def _play_file(self) -> None:
        import av

        origin = self.origin if self.origin is not None else time.monotonic()
        played = 0.0  # seconds of video before this pass (loops)
        while not self._stop.is_set():
            last = 0.0
            try:
                container = av.open(str(self.spec.target))
            except (av.error.FFmpegError, OSError) as exc:
                raise MediaError(
                    f"camera {self.spec.camera}: {self.spec.target}: cannot open as a video ({exc})"
                ) from exc
            with container:
                stream = container.streams.video[0]
                t0 = stream.start_time or 0
                base = stream.time_base or Fraction(1, 90000)
                step = 1.0 / float(stream.average_rate or 30)
                for n, frame in enumerate(container.decode(stream)):
                    t = float((frame.pts - t0) * base) if frame.pts is not None else n * step
                    due = origin + played + t
                    if self._stop.wait(max(0.0, due - time.monotonic())):
                        return
                    self._deliver(to_bgr(frame))
                    last = t
            played += last + step
            if not self.loop:
                self.error = f"{self.spec.describe()} ended"
                self.ended = True
                return
