"""A live Foxglove view over WebSocket (`foxglove-sdk`): open Foxglove, "Open connection",
`ws://HOST:PORT`.

Channels (all stamped with the set's stamp):
- `/light3dpose/scene` (foxglove.SceneUpdate, frame `world`): per person a sphere per joint, a
  line list of the limbs and its id as a label, in the id's colour; each update replaces the last;
- `/light3dpose/skeletons` (JSON): `{"stamp_ns", "num_cameras", "people": [lift's person
  records]}`, for scripts and the Raw Messages panel;
- `/tf` (foxglove.FrameTransforms): world -> each camera's optical frame (x right, y down,
  z forward), sent with every set since a WebSocket has no latched topics;
- `/<camera>/image/compressed` (JPEG) and `/<camera>/calibration` (foxglove.CameraCalibration),
  so the Image panel draws the scene over each view.
The server binds 127.0.0.1 unless a host is given; port 0 picks a free one (`port`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

import cv2
import numpy as np

from ..geometry import Camera
from ..layout import CMU14_LIMBS, person_color
from ..msgs.names import NODE_NAME, WORLD_FRAME
from ..types import Skeleton3D

LOG = logging.getLogger(__name__)
DEFAULT_HOST = "127.0.0.1"
SCENE_TOPIC = f"/{NODE_NAME}/scene"
SKELETONS_TOPIC = f"/{NODE_NAME}/skeletons"
SKELETONS_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "stamp_ns": {"type": "integer"},
        "num_cameras": {"type": "integer"},
        "people": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "id": {"type": "integer"},
                    "score": {"type": "number"},
                    "joints": {"type": "array", "items": {"type": ["array", "null"]}},
                },
            },
        },
    },
}


class FoxgloveError(ValueError):
    """The server cannot start (port taken, bad address)."""


def parse_endpoint(spec: str) -> tuple[str, int]:
    """'8765' -> ('127.0.0.1', 8765); 'HOST:PORT' -> (HOST, PORT); '[::1]:8765' for IPv6."""
    host, sep, port = spec.rpartition(":")
    host = host.strip("[]") if sep else DEFAULT_HOST
    try:
        number = int(port)
    except ValueError:
        raise FoxgloveError(f"--foxglove {spec!r}: expected [HOST:]PORT") from None
    if not 0 <= number <= 65535 or not host:
        raise FoxgloveError(f"--foxglove {spec!r}: expected [HOST:]PORT, port 0..65535")
    return host, number


def _stamp(stamp_ns: int) -> Any:
    from foxglove.messages import Timestamp

    return Timestamp(int(stamp_ns // 1_000_000_000), int(stamp_ns % 1_000_000_000))


def _color(pid: int) -> Any:
    from foxglove.messages import Color

    r, g, b = person_color(pid)
    return Color(r=r, g=g, b=b, a=1.0)


class FoxgloveView:
    """The WebSocket server and its channels (module doc); `publish` from any one thread."""

    def __init__(
        self,
        host: str,
        port: int,
        cameras: Mapping[str, Camera],
        frame_id: str = WORLD_FRAME,
        image_width: int = 960,
        jpeg_quality: int = 80,
    ) -> None:
        import foxglove
        from foxglove import channels as ch

        self.frame_id, self.image_width, self.jpeg_quality = frame_id, image_width, jpeg_quality
        self.cameras = dict(cameras)
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=NODE_NAME, host=host, port=port, context=self.context)
        except Exception as exc:  # the SDK raises its own RuntimeError for a bind failure
            raise FoxgloveError(f"--foxglove {host}:{port}: cannot start the server ({exc})") from exc
        self.host, self.port = host, int(self.server.port)
        ctx = self.context
        self.scene = ch.SceneUpdateChannel(SCENE_TOPIC, context=ctx)
        self.tf = ch.FrameTransformsChannel("/tf", context=ctx)
        self.skeletons = foxglove.Channel(SKELETONS_TOPIC, schema=SKELETONS_SCHEMA, context=ctx)
        self.images = {
            n: ch.CompressedImageChannel(f"/{n}/image/compressed", context=ctx) for n in self.cameras
        }
        self.calibrations = {
            n: ch.CameraCalibrationChannel(f"/{n}/calibration", context=ctx) for n in self.cameras
        }
        self.published = 0

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def publish(
        self,
        stamp_ns: int,
        skeletons: Sequence[Skeleton3D],
        num_cameras: int = 0,
        images: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        """One set: scene, skeletons JSON, /tf, and (when given) the images + calibrations."""
        t = int(stamp_ns)
        self.tf.log(self._transforms(t), log_time=t)
        self.scene.log(self._scene(t, skeletons), log_time=t)
        people = []
        for i, person in enumerate(skeletons):
            rec = person.to_json()
            rec["id"] = person.id if person.id >= 0 else i
            people.append(rec)
        self.skeletons.log({"stamp_ns": t, "num_cameras": int(num_cameras), "people": people}, log_time=t)
        for name, image in (images or {}).items():
            if name in self.images:
                self._image(name, t, image)
        self.published += 1

    def _transforms(self, t: int) -> Any:
        from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Vector3
        from scipy.spatial.transform import Rotation

        out = []
        for name, cam in self.cameras.items():
            qx, qy, qz, qw = Rotation.from_matrix(cam.R.T).as_quat()
            cx, cy, cz = (float(v) for v in cam.center)
            out.append(
                FrameTransform(
                    timestamp=_stamp(t),
                    parent_frame_id=self.frame_id,
                    child_frame_id=name,
                    translation=Vector3(x=cx, y=cy, z=cz),
                    rotation=Quaternion(x=float(qx), y=float(qy), z=float(qz), w=float(qw)),
                )
            )
        return FrameTransforms(transforms=out)

    def _scene(self, t: int, skeletons: Sequence[Skeleton3D]) -> Any:
        from foxglove.messages import (
            LinePrimitive,
            LinePrimitiveLineType,
            Point3,
            Pose,
            Quaternion,
            SceneEntity,
            SceneEntityDeletion,
            SceneEntityDeletionType,
            SceneUpdate,
            SpherePrimitive,
            TextPrimitive,
            Vector3,
        )

        identity = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        entities = []
        for i, person in enumerate(skeletons):
            pid = person.id if person.id >= 0 else i
            color, ok, j = _color(pid), person.valid, person.joints
            spheres = [
                SpherePrimitive(
                    pose=Pose(
                        position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])), orientation=identity
                    ),
                    size=Vector3(x=0.06, y=0.06, z=0.06),
                    color=color,
                )
                for p, good in zip(j, ok)
                if good
            ]
            points = [
                Point3(x=float(j[k][0]), y=float(j[k][1]), z=float(j[k][2]))
                for a, b in CMU14_LIMBS
                if ok[a] and ok[b]
                for k in (a, b)
            ]
            lines = (
                [
                    LinePrimitive(
                        type=LinePrimitiveLineType.LineList, thickness=0.025, points=points, color=color
                    )
                ]
                if points
                else []
            )
            texts = []
            if ok.any():
                top = j[ok][np.argmax(j[ok][:, 2])]
                texts = [
                    TextPrimitive(
                        pose=Pose(
                            position=Vector3(x=float(top[0]), y=float(top[1]), z=float(top[2]) + 0.25),
                            orientation=identity,
                        ),
                        billboard=True,
                        font_size=18.0,
                        scale_invariant=True,
                        color=color,
                        text=str(pid),
                    )
                ]
            entities.append(
                SceneEntity(
                    timestamp=_stamp(t),
                    frame_id=self.frame_id,
                    id=f"person_{pid}",
                    spheres=spheres,
                    lines=lines,
                    texts=texts,
                )
            )
        return SceneUpdate(
            deletions=[SceneEntityDeletion(timestamp=_stamp(t), type=SceneEntityDeletionType.All)],
            entities=entities,
        )

    def _image(self, name: str, t: int, image: np.ndarray) -> None:
        from foxglove.messages import CameraCalibration, CompressedImage

        h, w = image.shape[:2]
        cam = self.cameras[name]
        if w > self.image_width:
            size = (self.image_width, max(1, round(h * self.image_width / w)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            return
        self.images[name].log(
            CompressedImage(timestamp=_stamp(t), frame_id=name, data=buf.tobytes(), format="jpeg"), log_time=t
        )
        if (cam.width, cam.height) != (image.shape[1], image.shape[0]):
            cam = cam.scaled(image.shape[1], image.shape[0])
        K = cam.K.ravel().tolist()
        P = np.hstack([cam.K, np.zeros((3, 1))]).ravel().tolist()
        dist = [float(v) for v in np.ravel(cam.dist)]
        self.calibrations[name].log(
            CameraCalibration(
                timestamp=_stamp(t),
                frame_id=name,
                width=int(cam.width),
                height=int(cam.height),
                distortion_model="plumb_bob",
                D=dist,
                K=K,
                R=np.eye(3).ravel().tolist(),
                P=P,
            ),
            log_time=t,
        )

    def close(self) -> None:
        try:
            self.server.stop()
        except Exception as exc:  # a server already gone: nothing left to close
            LOG.debug("foxglove server stop: %s", exc)
