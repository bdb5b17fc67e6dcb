"""Demo frames written into real videos (PyAV, H.264), for the tests of `video` and `live`."""

from __future__ import annotations

from pathlib import Path

import av
import cv2
import numpy as np
from conftest import read_image

FRAMES = 3
RATE = 5  # frames per second of the videos (make-bag's default rate too)
SIZE = (960, 540)  # half the demo's 1920x1080, as the replay tests


def write_video(
    path: Path, frames: list[np.ndarray], rate: int = RATE, lead: int = 0, lossless: bool = False
) -> Path:
    """A video of BGR frames at `rate`, after `lead` black frames (a camera started early: its
    frames are delayed by lead / rate seconds): H.264 yuv420p as cameras write it, or
    `lossless` (libx264rgb, qp 0: the very pixels back)."""
    with av.open(str(path), "w") as out:
        s = out.add_stream("libx264rgb" if lossless else "libx264", rate=rate)
        s.width, s.height = frames[0].shape[1], frames[0].shape[0]
        s.pix_fmt = "bgr24" if lossless else "yuv420p"
        s.options = {"qp": "0"} if lossless else {"crf": "12"}
        for im in [np.zeros_like(frames[0])] * lead + frames:
            if lossless:
                frame = av.VideoFrame.from_ndarray(im, format="bgr24")
            else:  # OpenCV's BT.601 conversion: swscale's darkens the frames by 1-3 levels
                yuv = cv2.cvtColor(im, cv2.COLOR_BGR2YUV_I420)
                # cv2's stubs give every image a union of dtypes; I420 of BGR bytes is bytes
                frame = av.VideoFrame.from_ndarray(yuv, format="yuv420p")  # type: ignore[arg-type]
            for packet in s.encode(frame):
                out.mux(packet)
        for packet in s.encode():
            out.mux(packet)
    return path


def demo_frames(demo_dir: Path, cam: str, n: int = FRAMES) -> list[np.ndarray]:
    files = sorted((demo_dir / cam).glob("*.jpg"))[:n]
    return [cv2.resize(read_image(f), SIZE, interpolation=cv2.INTER_AREA) for f in files]
