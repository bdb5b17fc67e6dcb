"""The outputs of `video` and `live`, any subset: MCAP (replay's topics), JSONL (lift's format),
TRC (one file per person), C3D, an overlay video (the contact sheet of every set), and the live
Foxglove view.

Every file is written under a temporary name beside its target and moved into place by `close`
(`outfiles`): an interrupted run (Ctrl-C, SIGTERM) keeps complete files of every set before the
interruption, a failed one leaves none. No output may be one of the inputs.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from ..geometry import Camera
from ..mocap.series import People, person_id
from ..msgs.names import WORLD_FRAME
from ..outfiles import SameFileError, atomic_output, refuse_same
from ..types import Skeleton3D

LOG = logging.getLogger(__name__)


class OutputError(ValueError):
    """An output that cannot be written (its path names what is wrong)."""


@dataclass
class OutputOptions:
    """Where the results go; None = not written."""

    mcap: Path | None = None
    jsonl: Path | None = None
    trc: Path | None = None  # with `person`: that file; else <stem>_P<id>.trc each
    c3d: Path | None = None
    overlay: Path | None = None  # .mp4 / .mkv / .avi
    person: int | None = None  # the one person of --trc
    units: str = "m"  # TRC and C3D
    trc_axes: str = "opensim"  # mocap.series.AXES
    c3d_axes: str = "world"
    include_images: bool = False  # MCAP: the camera images (JPEG) beside the results
    frame_id: str = WORLD_FRAME
    foxglove: str | None = None  # [HOST:]PORT of the live view
    time_origin_ns: int | None = None  # TRC Time 0 (None: the first set's stamp)

    def nothing(self) -> bool:
        """No file and no view: a run would be lost."""
        return not self.paths() and self.foxglove is None

    def paths(self) -> list[tuple[Path, str]]:
        return [
            (p, what)
            for p, what in (
                (self.mcap, "-o"),
                (self.jsonl, "--jsonl"),
                (self.trc, "--trc"),
                (self.c3d, "--c3d"),
                (self.overlay, "--overlay"),
            )
            if p is not None
        ]

    def check(self, inputs: Sequence[str | Path]) -> None:
        """Refuse an output that is an input, two outputs on one path, bad suffixes."""
        seen: dict[Path, str] = {}
        for path, what in self.paths():
            try:
                refuse_same(path, inputs, what)
            except SameFileError as exc:
                raise OutputError(str(exc)) from exc
            key = path.resolve()
            if key in seen:
                raise OutputError(f"{path}: given to both {seen[key]} and {what}")
            seen[key] = what
        if self.include_images and self.mcap is None:
            raise OutputError("--include-images: the images go into the MCAP: give -o OUT.mcap")
        if self.person is not None and self.trc is None:
            raise OutputError(f"--person {self.person}: picks the person of --trc: give --trc")
        if self.mcap is not None and self.mcap.suffix != ".mcap":
            raise OutputError(f"-o {self.mcap}: the output must be a .mcap file")
        if self.c3d is not None and self.c3d.suffix.lower() != ".c3d":
            raise OutputError(f"--c3d {self.c3d}: the file must end in .c3d")
        if self.overlay is not None and self.overlay.suffix.lower() not in (".mp4", ".mkv", ".avi", ".mov"):
            raise OutputError(f"--overlay {self.overlay}: expected a .mp4, .mkv, .avi or .mov file")


class _Streamed:
    """A file written as the run goes, through `atomic_output` (kept or dropped by close)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._stack = contextlib.ExitStack()
        self.tmp: Path = self._stack.enter_context(atomic_output(path))

    def close(self, keep: bool) -> None:
        if keep:
            self._stack.close()  # renamed into place
        else:
            self._stack.__exit__(RuntimeError, RuntimeError("discarded"), None)


class OverlayVideo:
    """The contact sheet of every set as H.264 frames at the sets' own times (variable rate,
    millisecond timestamps); every sheet has the first one's size (missing views are blank)."""

    def __init__(self, path: Path, cameras: Mapping[str, Camera]) -> None:
        import av

        self.file = _Streamed(path)
        self.cameras = dict(cameras)
        self._av = av
        self._out = av.open(str(self.file.tmp), "w")
        self._stream: Any = None
        self._first: int | None = None
        self._last_pts = -1
        self._last: dict[str, np.ndarray] = {}
        self.frames = 0

    def write(
        self,
        stamp_ns: int,
        images: Mapping[str, np.ndarray],
        views: Mapping[str, Camera],
        skeletons: Sequence[Skeleton3D],
        caption: str,
    ) -> None:
        from ..bags.contact_sheet import contact_sheet

        full, cams = {}, {}
        for name, cam in self.cameras.items():  # every camera, so every sheet has one size
            if name in images:
                self._last[name] = images[name]
                full[name], cams[name] = images[name], views.get(name, cam)
            else:
                shape = self._last[name].shape if name in self._last else (cam.height, cam.width, 3)
                full[name], cams[name] = np.zeros(shape, np.uint8), cam
        sheet = contact_sheet(full, cams, skeletons, caption=caption)
        if self._stream is None:
            h, w = sheet.shape[0] // 2 * 2, sheet.shape[1] // 2 * 2  # yuv420p: even sizes
            self._stream = s = self._out.add_stream("libx264", rate=1000)
            s.width, s.height, s.pix_fmt = w, h, "yuv420p"
            s.time_base = Fraction(1, 1000)
            s.options = {"crf": "20", "preset": "veryfast"}
            self._first = stamp_ns
        s = self._stream
        sheet = np.ascontiguousarray(sheet[: s.height, : s.width])
        if sheet.shape[:2] != (s.height, s.width):
            import cv2

            sheet = cv2.resize(sheet, (s.width, s.height))
        pts = max(self._last_pts + 1, int(round((stamp_ns - (self._first or 0)) / 1e6)))
        frame = self._av.VideoFrame.from_ndarray(sheet.astype(np.uint8), format="bgr24")
        frame.pts, frame.time_base = pts, Fraction(1, 1000)
        self._last_pts = pts
        for packet in s.encode(frame):
            self._out.mux(packet)
        self.frames += 1

    def close(self, keep: bool) -> None:
        try:
            if self._stream is not None:
                for packet in self._stream.encode():
                    self._out.mux(packet)
        finally:
            self._out.close()
            self.file.close(keep and self.frames > 0)


class Outputs:
    """Opens the chosen outputs; `write` one set at a time; `close(keep)` finalizes them all.

    cameras: the rig (its /tf_static in the MCAP, the sheet's tiles, the Foxglove frames)."""

    def __init__(
        self, options: OutputOptions, cameras: Mapping[str, Camera], inputs: Sequence[str | Path]
    ) -> None:
        options.check(inputs)
        self.o, self.cameras, self.inputs = options, dict(cameras), list(inputs)
        self.people = People()
        self.written: list[Path] = []
        self._mcap: Any = None
        self._topics: Any = None
        self._jsonl: _Streamed | None = None
        self._jsonl_file: Any = None
        self.overlay: OverlayVideo | None = None
        self.view: Any = None
        self._tf_done = False
        self._closed = False
        self._lock = threading.Lock()  # live: the last stage writes, the main thread closes
        try:
            self._open()
        except BaseException:
            self.close(keep=False)
            raise

    def _open(self) -> None:
        o = self.o
        if o.mcap is not None:
            from ..bags.outputs import ResultTopics
            from ..bags.writer import BagWriter

            self._topics = ResultTopics(frame_id=o.frame_id)
            self._mcap = BagWriter(o.mcap, overwrite=True)
            self._topics.declare(self._mcap)
            if o.include_images:
                for name in self.cameras:
                    image_topic, info_topic = self._camera_topics(name)
                    self._mcap.add_topic(image_topic, "sensor_msgs/msg/CompressedImage")
                    self._mcap.add_topic(info_topic, "sensor_msgs/msg/CameraInfo")
        if o.jsonl is not None:
            self._jsonl = _Streamed(o.jsonl)
            self._jsonl_file = self._jsonl.tmp.open("w")
        if o.overlay is not None:
            self.overlay = OverlayVideo(o.overlay, self.cameras)
        if o.foxglove is not None:
            from .foxglove_view import FoxgloveView, parse_endpoint

            host, port = parse_endpoint(o.foxglove)
            self.view = FoxgloveView(host, port, self.cameras, o.frame_id)

    @staticmethod
    def _camera_topics(name: str) -> tuple[str, str]:
        """The (image, camera_info) topics of a camera, as the node and make-bag name them."""
        from ..msgs.names import camera_topics

        return camera_topics(name, compressed=True)

    @property
    def needs_images(self) -> bool:
        """Whether `write` wants the set's images (overlay, Foxglove, MCAP inputs)."""
        return self.overlay is not None or self.view is not None or self.o.include_images

    def write(
        self,
        stamp_ns: int,
        skeletons: Sequence[Skeleton3D],
        num_cameras: int,
        images: Mapping[str, np.ndarray] | None = None,
        views: Mapping[str, Camera] | None = None,
        caption: str = "",
    ) -> None:
        """One set's results (and its images, for the outputs that show them); ignored once
        the outputs are closed."""
        with self._lock:
            if not self._closed:
                self._write(stamp_ns, list(skeletons), num_cameras, images, views, caption)

    def _write(
        self,
        stamp_ns: int,
        skeletons: list[Skeleton3D],
        num_cameras: int,
        images: Mapping[str, np.ndarray] | None,
        views: Mapping[str, Camera] | None,
        caption: str,
    ) -> None:
        self.people.add(stamp_ns, skeletons)
        if self._mcap is not None:
            if not self._tf_done:
                self._topics.write_camera_tf(self._mcap, self.cameras, {n: n for n in self.cameras}, stamp_ns)
                self._tf_done = True
            self._topics.write(self._mcap, stamp_ns, skeletons, num_cameras)
            if self.o.include_images and images:
                from ..msgs.sensor import bgr_to_compressed, camera_to_info

                make = self._topics.make
                for name, image in images.items():  # + CameraInfo: Foxglove projects the scene
                    image_topic, info_topic = self._camera_topics(name)
                    cam = (views or {}).get(name, self.cameras[name])
                    self._mcap.write_msg(
                        image_topic, stamp_ns, bgr_to_compressed(make, image, stamp_ns, name)
                    )
                    self._mcap.write_msg(info_topic, stamp_ns, camera_to_info(make, cam, stamp_ns, name))
        if self._jsonl_file is not None:
            people = []
            for i, person in enumerate(skeletons):
                rec = person.to_json()
                rec["id"] = person_id(person, i)
                people.append(rec)
            self._jsonl_file.write(json.dumps({"stamp_ns": int(stamp_ns), "people": people}) + "\n")
        if self.overlay is not None and images:
            self.overlay.write(stamp_ns, images, views or {}, skeletons, caption)
        if self.view is not None:
            self.view.publish(stamp_ns, skeletons, num_cameras, images)

    def trc_files(self) -> dict[int, Path]:
        """person id -> TRC path (`--person`: only that one, on the given path)."""
        trc = self.o.trc
        if trc is None:
            return {}
        if self.o.person is not None:
            return {self.o.person: trc}
        return {pid: trc.with_name(f"{trc.stem}_P{pid}{trc.suffix or '.trc'}") for pid in self.people.ids}

    def close(self, keep: bool = True) -> list[Path]:
        """Finalize every output (`keep=False`: remove them); returns the files written."""
        with self._lock:
            if self._closed:
                return self.written
            self._closed = True
        return self._close(keep)

    def _close(self, keep: bool) -> list[Path]:
        errors: list[str] = []

        def attempt(what: str, fn: Any) -> None:
            try:
                fn()
            except Exception as exc:  # finish the others, then report this one
                errors.append(f"{what}: {exc}")

        if self.view is not None:
            attempt("foxglove", self.view.close)
        mcap, jsonl, overlay = self._mcap, self._jsonl, self.overlay
        if mcap is not None and self.o.mcap is not None:
            attempt(str(self.o.mcap), lambda: mcap.close(keep=keep))
            self.written += [self.o.mcap] if keep else []
        if jsonl is not None:
            self._jsonl_file.close()
            attempt(str(jsonl.path), lambda: jsonl.close(keep))
            self.written += [jsonl.path] if keep else []
        if overlay is not None:
            attempt(str(overlay.file.path), lambda: overlay.close(keep))
            self.written += [overlay.file.path] if keep and overlay.frames else []
        if keep:
            self._write_mocap(attempt)
        if errors:
            raise OutputError("; ".join(errors))
        return self.written

    def _write_mocap(self, attempt: Any) -> None:
        from ..mocap.c3d import write_c3d
        from ..mocap.trc import write_trc

        people, o = self.people, self.o
        rate = people.rate()
        t0 = (
            o.time_origin_ns
            if o.time_origin_ns is not None
            else (people.stamps_ns[0] if people.stamps_ns else 0)
        )
        times = [(s - t0) / 1e9 for s in people.stamps_ns]
        files = self.trc_files()
        if o.trc is not None and not files:
            LOG.warning("--trc %s: nobody was found in %d sets: no TRC written", o.trc, len(people.stamps_ns))
        if o.person is not None and o.person not in people.ids:
            LOG.warning(
                "--person %d: never seen (ids seen: %s); %s has empty rows",
                o.person,
                people.ids or "none",
                o.trc,
            )
        for pid, path in files.items():

            def one(pid: int = pid, path: Path = path) -> None:
                refuse_same(path, self.inputs, "--trc")
                write_trc(path, times, people.joints(pid), rate, o.units, o.trc_axes)
                self.written.append(path)

            attempt(str(path), one)
        c3d_path = o.c3d
        if c3d_path is not None:

            def c3d() -> None:
                write_c3d(c3d_path, people, rate, o.units, o.c3d_axes)
                self.written.append(c3d_path)

            attempt(str(c3d_path), c3d)
